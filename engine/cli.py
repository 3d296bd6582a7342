"""The ``unilm-nav`` console script. ``main`` only parses arguments and calls a ``run(cfg)``.

Each subcommand lives with its part (``checkpoints``, ``engine``, later ``data_gen``, ``eval``,
``finetune``) and registers itself; modules named here must be cheap to import (heavy imports
happen inside ``run``), so ``unilm-nav parse`` never loads torch.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Modules exposing ``register(subparsers)``; each adds its subcommands with a ``handler``.
COMMAND_MODULES = (
    "unilm_nav.checkpoints.cli",
    "unilm_nav.engine.commands",
    "unilm_nav.engine.run_command",
    "unilm_nav.data_gen.cli",
    "unilm_nav.eval.cli",
    "unilm_nav.eval.demo",
    "unilm_nav.finetune.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="unilm-nav", description="UniLM-Nav: last-mile navigation with a local MLLM")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as error:
            if error.name != name:
                raise  # a real missing dependency inside the module: say so, do not hide the command
            continue  # that part has no commands yet
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        result = args.handler(args)
    except KeyboardInterrupt:
        return 130
    return result if isinstance(result, int) else 0


if __name__ == "__main__":
    sys.exit(main())

"""The ``unilm-nav`` console script. ``main`` only parses arguments and calls a ``run(cfg)``.

Each subcommand lives with its part (``checkpoints``, ``engine``, later ``data_gen``, ``eval``,
``finetune``) and registers itself; modules named here must be cheap to import (heavy imports
happen inside ``run``), so ``unilm-nav parse`` never loads torch.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from unilm_nav.errors import UserError

from .config_files import CommandParser

# Modules exposing ``register(subparsers)``; each adds its subcommands with a ``handler``.
COMMAND_MODULES = (
    "unilm_nav.checkpoints.cli",
    "unilm_nav.engine.commands",
    "unilm_nav.engine.run_command",
    "unilm_nav.engine.robot_logs.command",
    "unilm_nav.engine.serve.command",
    "unilm_nav.data_gen.cli",
    "unilm_nav.eval.cli",
    "unilm_nav.eval.demo",
    "unilm_nav.finetune.cli",
)


def _installed_version() -> str:
    """The installed distribution's version (pyproject's; CHANGELOG.md says what changed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("unilm-nav")
    except PackageNotFoundError:  # run from a checkout that was never installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="unilm-nav",
        description="UniLM-Nav: last-mile navigation with a local MLLM",
        epilog="--debug (anywhere) or UNILM_NAV_DEBUG=1: show the traceback of an input error",
    )
    parser.add_argument("--version", action="version", version=f"unilm-nav {_installed_version()}")
    # CommandParser: a plain ArgumentParser that adds a command's config-file flags only when needed
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=CommandParser)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as error:
            if not error.name or not (name == error.name or name.startswith(error.name + ".")):
                raise  # a real missing dependency inside the module: say so, do not hide the command
            continue  # that part (or its package) is not there yet: no commands from it
        module.register(subparsers)
    return parser


def _debug_requested(argv: list[str]) -> bool:
    """``--debug`` anywhere on the command line, or ``UNILM_NAV_DEBUG`` set to anything but 0/empty."""
    return "--debug" in argv or os.environ.get("UNILM_NAV_DEBUG", "") not in ("", "0")


def main(argv: list[str] | None = None) -> int:
    """Run one command. A ``UserError`` (a wrong file, field, flag or checkpoint: ``unilm_nav.errors``)
    is one line on stderr and exit status 2; ``--debug`` or ``UNILM_NAV_DEBUG=1`` re-raises it with its
    traceback. Anything else is a bug and keeps its traceback."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = _debug_requested(argv)
    args = build_parser().parse_args([a for a in argv if a != "--debug"])
    try:
        result = args.handler(args)
        sys.stdout.flush()  # here, so a closed pipe is caught below and not at interpreter exit
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader went away (`unilm-nav ... | head`): stop quietly, as a killed-by-SIGPIPE command
        # would (128 + 13); stdout goes to devnull so the interpreter's last flush cannot fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except UserError as error:
        if debug:
            raise
        print(f"unilm-nav {args.command}: {error}", file=sys.stderr)
        return 2
    return result if isinstance(result, int) else 0


if __name__ == "__main__":
    sys.exit(main())

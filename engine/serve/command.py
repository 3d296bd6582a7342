"""``unilm-nav serve``: parse the flags into a ``ServeConfig`` and call ``server.run`` (cheap to import)."""

from __future__ import annotations

import argparse
import functools

from ..cli_types import port_number, positive_int
from .config import MiB, ServeConfig

# ServeConfig key -> the flag that sets it (its argparse dest: the flag's name with "_" for "-")
FLAG_NAMES = {
    name: "--" + name.replace("_", "-")
    for name in (
        "backend",
        "model",
        "answers",
        "adapter",
        "device",
        "dtype",
        "preset",
        "served_model_name",
        "host",
        "port",
        "token_env",
        "max_batch_size",
        "batch_window_ms",
        "max_queue",
        "max_image_pixels",
        "max_images",
    )
}
FLAG_NAMES["max_request_bytes"] = "--max-request-mb"


class _DefaultStr(str):
    pass


class _DefaultInt(int):
    pass


class _DefaultFloat(float):
    pass


_DEFAULTS = {str: _DefaultStr, int: _DefaultInt, float: _DefaultFloat}


def _left_out(value):
    """``value`` marked as a flag's default, so that a config file's key is not overridden by it; it
    still equals the plain value (``args.host == "127.0.0.1"``)."""
    return _DEFAULTS[type(value)](value)


def _is_left_out(value) -> bool:
    return type(value) in _DEFAULTS.values()


@functools.cache
def serve_schema():
    """``serve``'s config file: every ``ServeConfig`` field (docs/config.md)."""
    from ..config_files import ConfigSchema

    return ConfigSchema(command="serve", root=ServeConfig, flags=FLAG_NAMES)


def config_from_args(args: argparse.Namespace) -> ServeConfig:
    """The ``ServeConfig`` of a ``serve`` command line: the dataclass's defaults (``--model``: the
    embedded model), then the config files (``--config``), then the dotted flags and the flags."""
    from unilm_nav.checkpoints.registry import DEFAULT_MODEL

    from ..config_files import build_config, config_values

    schema = serve_schema()
    found = config_values(schema, args)
    given = {}
    for key, flag in FLAG_NAMES.items():
        value = getattr(args, flag[2:].replace("-", "_"), None)
        if value is None or _is_left_out(value):
            continue
        given[key] = int(value * MiB) if key == "max_request_bytes" else value
    found.merge_flags(given, FLAG_NAMES)
    fixed = {} if "model" in found.values else {"model": DEFAULT_MODEL}
    return build_config(schema, found, fixed=fixed)


def _run(args: argparse.Namespace) -> int:
    from .server import run

    cfg = config_from_args(args)
    if args.print_config:
        from ..config_files import config_yaml

        print(config_yaml(serve_schema(), cfg), end="")
        return 0
    return run(cfg)


def register(subparsers: argparse._SubParsersAction) -> None:
    from unilm_nav.checkpoints.registry import DEFAULT_MODEL

    defaults = ServeConfig()
    parser = subparsers.add_parser(
        "serve", help="serve a model over HTTP: OpenAI chat completions and /v1/last-mile (docs/serve.md)"
    )
    parser.add_argument(
        "--backend",
        default=_left_out("transformers"),
        help="how the model runs: any registered backend (transformers, vllm, replay, ...)",
    )
    parser.add_argument(
        "--model",
        default=_left_out(DEFAULT_MODEL),
        help="registry name, Hugging Face id (local cache) or directory",
    )
    parser.add_argument("--answers", help="recorded answers (replay backend)")
    parser.add_argument("--adapter", help="LoRA adapter directory")
    parser.add_argument("--device", default=_left_out("auto"))
    parser.add_argument("--dtype", default=_left_out("auto"))
    parser.add_argument("--preset", default=_left_out("default"), help="pipeline preset of /v1/last-mile")
    parser.add_argument(
        "--served-model-name", default=_left_out(""), help="the model name clients send (default: --model)"
    )
    parser.add_argument(
        "--host",
        default=_left_out(defaults.host),
        help="address to listen on (default 127.0.0.1: this machine only)",
    )
    parser.add_argument(
        "--port",
        type=port_number,
        default=_left_out(defaults.port),
        help="port (0: a free one, printed at start)",
    )
    parser.add_argument(
        "--token-env", metavar="VAR", help="require 'Authorization: Bearer $VAR' on every route but /health"
    )
    parser.add_argument(
        "--max-batch-size",
        type=positive_int,
        default=_left_out(defaults.max_batch_size),
        help="requests per backend call",
    )
    parser.add_argument(
        "--batch-window-ms",
        type=float,
        default=_left_out(defaults.batch_window_ms),
        help="how long a request waits for others to share its backend call",
    )
    parser.add_argument(
        "--max-queue",
        type=int,
        default=_left_out(defaults.max_queue),
        help="requests waiting or running before new ones get 429",
    )
    parser.add_argument(
        "--max-request-mb",
        type=float,
        default=_left_out(defaults.max_request_bytes / MiB),
        help="largest request body (413 above)",
    )
    parser.add_argument(
        "--max-image-pixels",
        type=int,
        default=_left_out(defaults.max_image_pixels),
        help="largest image, width x height (413 above)",
    )
    parser.add_argument(
        "--max-images",
        type=int,
        default=_left_out(defaults.max_images),
        help="most images per request / views per episode (413 above)",
    )
    from ..config_files import add_config_options

    add_config_options(parser, serve_schema)
    parser.set_defaults(handler=_run)

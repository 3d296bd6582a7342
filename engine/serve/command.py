"""``unilm-nav serve``: parse the flags into a ``ServeConfig`` and call ``server.run`` (cheap to import)."""

from __future__ import annotations

import argparse

from ..cli_types import port_number, positive_int
from .config import MiB, ServeConfig


def config_from_args(args: argparse.Namespace) -> ServeConfig:
    return ServeConfig(
        backend=args.backend,
        model=args.model,
        answers=args.answers,
        adapter=args.adapter,
        device=args.device,
        dtype=args.dtype,
        preset=args.preset,
        served_model_name=args.served_model_name,
        host=args.host,
        port=args.port,
        token_env=args.token_env,
        max_batch_size=args.max_batch_size,
        batch_window_ms=args.batch_window_ms,
        max_queue=args.max_queue,
        max_request_bytes=int(args.max_request_mb * MiB),
        max_image_pixels=args.max_image_pixels,
        max_images=args.max_images,
    )


def _run(args: argparse.Namespace) -> int:
    from .server import run

    return run(config_from_args(args))


def register(subparsers: argparse._SubParsersAction) -> None:
    from unilm_nav.checkpoints.registry import DEFAULT_MODEL

    defaults = ServeConfig()
    parser = subparsers.add_parser(
        "serve", help="serve a model over HTTP: OpenAI chat completions and /v1/last-mile (docs/serve.md)"
    )
    parser.add_argument(
        "--backend",
        default="transformers",
        help="how the model runs: any registered backend (transformers, vllm, replay, ...)",
    )
    parser.add_argument(
        "--model", default=DEFAULT_MODEL, help="registry name, Hugging Face id (local cache) or directory"
    )
    parser.add_argument("--answers", help="recorded answers (replay backend)")
    parser.add_argument("--adapter", help="LoRA adapter directory")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--dtype", default="auto")
    parser.add_argument("--preset", default="default", help="pipeline preset of /v1/last-mile")
    parser.add_argument(
        "--served-model-name", default="", help="the model name clients send (default: --model)"
    )
    parser.add_argument(
        "--host", default=defaults.host, help="address to listen on (default 127.0.0.1: this machine only)"
    )
    parser.add_argument(
        "--port", type=port_number, default=defaults.port, help="port (0: a free one, printed at start)"
    )
    parser.add_argument(
        "--token-env", metavar="VAR", help="require 'Authorization: Bearer $VAR' on every route but /health"
    )
    parser.add_argument(
        "--max-batch-size",
        type=positive_int,
        default=defaults.max_batch_size,
        help="requests per backend call",
    )
    parser.add_argument(
        "--batch-window-ms",
        type=float,
        default=defaults.batch_window_ms,
        help="how long a request waits for others to share its backend call",
    )
    parser.add_argument(
        "--max-queue",
        type=int,
        default=defaults.max_queue,
        help="requests waiting or running before new ones get 429",
    )
    parser.add_argument(
        "--max-request-mb",
        type=float,
        default=defaults.max_request_bytes / MiB,
        help="largest request body (413 above)",
    )
    parser.add_argument(
        "--max-image-pixels",
        type=int,
        default=defaults.max_image_pixels,
        help="largest image, width x height (413 above)",
    )
    parser.add_argument(
        "--max-images",
        type=int,
        default=defaults.max_images,
        help="most images per request / views per episode (413 above)",
    )
    parser.set_defaults(handler=_run)

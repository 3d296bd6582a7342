"""Engine subcommands: ``parse`` (model text → pixels), ``generate`` (one request), ``bench engine``."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass


@dataclass(frozen=True)
class GenerateConfig:
    """``unilm-nav generate``: one request through a backend; prints the answer text."""

    model: str
    prompt: str
    images: tuple[str, ...] = ()
    schema: str | None = None
    backend: str = "transformers"
    answers: str | None = None
    stage: str = "generic"
    max_new_tokens: int = 128
    temperature: float = 0.0
    device: str = "auto"
    dtype: str = "auto"
    adapter: str | None = None
    allow_pickle_weights: bool = False


def load_image(path: str):
    import numpy as np
    from PIL import Image

    try:
        with Image.open(path) as image:
            return np.asarray(image.convert("RGB"), dtype=np.uint8)
    except (FileNotFoundError, OSError) as error:
        raise SystemExit(f"unilm-nav: cannot read image {path}: {error}") from None


def run_generate(cfg: GenerateConfig):
    from .backends import BackendConfig, create_backend
    from .types import Grammar, Request, SamplingParams

    grammar = None
    if cfg.schema:
        try:
            with open(cfg.schema) as handle:
                grammar = Grammar("json_schema", json.load(handle))
        except (OSError, json.JSONDecodeError) as error:
            raise SystemExit(f"unilm-nav: --schema {cfg.schema}: {error}") from None
    backend = create_backend(
        cfg.backend,
        BackendConfig(model=cfg.model, answers=cfg.answers, device=cfg.device, dtype=cfg.dtype, adapter=cfg.adapter,
                      allow_pickle_weights=cfg.allow_pickle_weights),
    )
    request = Request(
        text=cfg.prompt,
        images=tuple(load_image(p) for p in cfg.images),
        stage=cfg.stage,
        grammar=grammar,
        sampling=SamplingParams(max_new_tokens=cfg.max_new_tokens, temperature=cfg.temperature),
    )
    generation = backend.generate_one(request)
    print(generation.text)
    return generation


def run_parse_command(args: argparse.Namespace) -> int:
    from .formats.cli_parse import ParseConfig, run
    from .formats.errors import FormatParseError, UnknownFormatError

    cfg = ParseConfig(
        format=args.format,
        width=args.width,
        height=args.height,
        resized_width=args.resized_width,
        resized_height=args.resized_height,
        num_views=args.num_views,
    )
    try:
        result = run(cfg, sys.stdin.read())
    except (FormatParseError, UnknownFormatError, ValueError) as error:
        payload = error.to_dict() if hasattr(error, "to_dict") else {"error": type(error).__name__, "reason": str(error)}
        print(json.dumps(payload), file=sys.stderr)
        return 2
    print(json.dumps(result))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parse = subparsers.add_parser("parse", help="parse model text from stdin into pixel coordinates (JSON)")
    parse.add_argument("--format", required=True, help="qwen3-vl, qwen2.5-vl, robobrain2.0, robobrain2.5, normalized, view-id, base-pose")
    parse.add_argument("--width", type=int, help="width of the image as stored (pixels)")
    parse.add_argument("--height", type=int, help="height of the image as stored (pixels)")
    parse.add_argument("--resized-width", type=int, help="width the vision encoder saw (absolute-pixel formats)")
    parse.add_argument("--resized-height", type=int, help="height the vision encoder saw (absolute-pixel formats)")
    parse.add_argument("--num-views", type=int, help="number of views K (view-id)")
    parse.set_defaults(handler=run_parse_command)

    generate = subparsers.add_parser("generate", help="run one request and print the answer text")
    generate.add_argument("--model", required=True, help="registry name, Hugging Face id (local cache) or directory")
    generate.add_argument("--image", action="append", default=[], help="image file; repeat for several")
    generate.add_argument("--prompt", required=True)
    generate.add_argument("--schema", help="JSON schema file constraining the answer")
    generate.add_argument("--backend", default="transformers")
    generate.add_argument("--answers", help="recorded answers (replay backend)")
    generate.add_argument("--max-new-tokens", type=int, default=128)
    generate.add_argument("--temperature", type=float, default=0.0)
    generate.add_argument("--device", default="auto")
    generate.add_argument("--dtype", default="auto")
    generate.add_argument("--adapter", help="LoRA adapter directory")
    generate.add_argument("--allow-pickle-weights", action="store_true", help="also load .bin/.pt weights")
    generate.set_defaults(
        handler=lambda a: run_generate(
            GenerateConfig(model=a.model, prompt=a.prompt, images=tuple(a.image), schema=a.schema, backend=a.backend,
                           answers=a.answers, max_new_tokens=a.max_new_tokens, temperature=a.temperature,
                           device=a.device, dtype=a.dtype, adapter=a.adapter,
                           allow_pickle_weights=a.allow_pickle_weights)
        )
    )

    bench = subparsers.add_parser("bench", help="benchmarks")
    bench_sub = bench.add_subparsers(dest="bench_command", required=True)
    engine = bench_sub.add_parser("engine", help="batched engine vs a sequential generate loop")
    from .bench import add_arguments, config_from_args, run as run_bench

    add_arguments(engine)
    engine.set_defaults(handler=lambda a: run_bench(config_from_args(a)))

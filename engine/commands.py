"""Engine subcommands: ``parse`` (model text → pixels), ``generate`` (one request), ``bench engine``."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass

from unilm_nav.errors import UserError

from .backend_flags import ClientSettings
from .cli_types import device_name, non_negative_float, non_negative_int, positive_int


class CommandInputError(UserError, ValueError):
    """A file or value named on the command line (``--image``, ``--schema``, stdin, a flag) is unusable;
    the message names it and says what was expected."""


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
    client: ClientSettings | None = None  # --backend openai: the server (backend_flags)


def load_image(path: str):
    import numpy as np
    from PIL import Image

    try:
        with Image.open(path) as image:
            return np.asarray(image.convert("RGB"), dtype=np.uint8)
    except FileNotFoundError:
        raise CommandInputError(f"--image {path}: no such file") from None
    except (
        OSError,
        ValueError,
        Image.DecompressionBombError,
    ) as error:  # PIL: UnidentifiedImageError is an OSError
        raise CommandInputError(f"--image {path}: not a readable image ({error})") from None


def load_schema(path: str):
    """The JSON schema in ``path`` (a JSON object, UTF-8), or a ``CommandInputError`` naming the file."""
    try:
        with open(path, encoding="utf-8") as handle:
            schema = json.load(handle)
    except FileNotFoundError:
        raise CommandInputError(f"--schema {path}: no such file") from None
    except OSError as error:
        raise CommandInputError(f"--schema {path}: cannot be read ({error.strerror or error})") from None
    except UnicodeDecodeError as error:
        raise CommandInputError(
            f"--schema {path}: not UTF-8 text (byte {error.object[error.start]:#04x} at offset {error.start})"
        ) from None
    except (json.JSONDecodeError, RecursionError) as error:
        raise CommandInputError(f"--schema {path}: not valid JSON ({error})") from None
    if not isinstance(schema, dict):
        raise CommandInputError(
            f"--schema {path}: a JSON schema is a JSON object, got a {type(schema).__name__}"
        )
    from .grammar_ops import GrammarError, check_grammar
    from .types import Grammar

    try:  # compiled without a tokenizer, so a bad schema is named before any model loads
        check_grammar(Grammar("json_schema", schema))
    except GrammarError as error:
        raise CommandInputError(f"--schema {path}: not a JSON schema xgrammar accepts ({error})") from None
    return schema


def run_generate(cfg: GenerateConfig):
    from .backends import BackendConfig, create_backend
    from .types import Grammar, Request, SamplingParams

    grammar = Grammar("json_schema", load_schema(cfg.schema)) if cfg.schema else None
    images = tuple(load_image(p) for p in cfg.images)  # before the model loads: a bad path fails at once
    config = BackendConfig(
        model=cfg.model,
        answers=cfg.answers,
        device=cfg.device,
        dtype=cfg.dtype,
        adapter=cfg.adapter,
        allow_pickle_weights=cfg.allow_pickle_weights,
    )
    backend = create_backend(cfg.backend, cfg.client.apply(config) if cfg.client else config)
    request = Request(
        text=cfg.prompt,
        images=images,
        stage=cfg.stage,
        grammar=grammar,
        sampling=SamplingParams(max_new_tokens=cfg.max_new_tokens, temperature=cfg.temperature),
    )
    generation = backend.generate_one(request)
    print(generation.text)
    return generation


def read_answer_from_stdin(stream=None) -> str:
    """stdin as UTF-8 text, at most ``MAX_TEXT_CHARS`` characters' worth of bytes (4 per character).

    Read as bytes and decoded strictly: Python's own stdin decoding would turn bytes that are not
    UTF-8 into lone surrogates and parse them as if they were text.
    """
    from .formats.base import MAX_TEXT_CHARS

    stream = sys.stdin.buffer if stream is None else stream
    limit = 4 * MAX_TEXT_CHARS
    data = stream.read(limit + 1)
    if len(data) > limit:
        raise CommandInputError(
            f"stdin: more than {limit} bytes; an answer is at most {MAX_TEXT_CHARS} characters"
        )
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise CommandInputError(
            f"stdin: not UTF-8 text (byte {data[error.start]:#04x} at offset {error.start}); pipe the model's "
            "answer as UTF-8"
        ) from None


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
        result = run(cfg, read_answer_from_stdin())
    except (FormatParseError, UnknownFormatError, ValueError) as error:
        payload = (
            error.to_dict()
            if hasattr(error, "to_dict")
            else {"error": type(error).__name__, "reason": str(error)}
        )
        print(json.dumps(payload), file=sys.stderr)
        return 2
    print(json.dumps(result))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parse = subparsers.add_parser("parse", help="parse model text from stdin into pixel coordinates (JSON)")
    parse.add_argument(
        "--format",
        required=True,
        help="qwen3-vl, qwen2.5-vl, robobrain2.0, robobrain2.5, normalized, view-id, base-pose",
    )
    parse.add_argument("--width", type=positive_int, help="width of the image as stored (pixels)")
    parse.add_argument("--height", type=positive_int, help="height of the image as stored (pixels)")
    parse.add_argument(
        "--resized-width", type=positive_int, help="width the vision encoder saw (absolute-pixel formats)"
    )
    parse.add_argument(
        "--resized-height", type=positive_int, help="height the vision encoder saw (absolute-pixel formats)"
    )
    parse.add_argument("--num-views", type=positive_int, help="number of views K (view-id)")
    parse.set_defaults(handler=run_parse_command)

    generate = subparsers.add_parser("generate", help="run one request and print the answer text")
    generate.add_argument(
        "--model", required=True, help="registry name, Hugging Face id (local cache) or directory"
    )
    generate.add_argument("--image", action="append", default=[], help="image file; repeat for several")
    generate.add_argument("--prompt", required=True)
    generate.add_argument("--schema", help="JSON schema file constraining the answer")
    generate.add_argument("--backend", type=_backend_name, default="transformers")
    generate.add_argument("--answers", help="recorded answers (replay backend)")
    generate.add_argument("--max-new-tokens", type=positive_int, default=128)
    generate.add_argument("--temperature", type=non_negative_float, default=0.0, help="0: greedy")
    generate.add_argument("--device", type=device_name, default="auto")
    generate.add_argument("--dtype", default="auto")
    generate.add_argument("--adapter", help="LoRA adapter directory")
    generate.add_argument("--allow-pickle-weights", action="store_true", help="also load .bin/.pt weights")
    from .backend_flags import add_backend_flags, client_settings_from_args

    add_backend_flags(generate)
    generate.set_defaults(
        handler=lambda a: run_generate(
            GenerateConfig(
                model=a.model,
                prompt=a.prompt,
                images=tuple(a.image),
                schema=a.schema,
                backend=a.backend,
                answers=a.answers,
                max_new_tokens=a.max_new_tokens,
                temperature=a.temperature,
                device=a.device,
                dtype=a.dtype,
                adapter=a.adapter,
                allow_pickle_weights=a.allow_pickle_weights,
                client=client_settings_from_args(a, a.backend),
            )
        )
    )

    bench = subparsers.add_parser("bench", help="benchmarks")
    bench_sub = bench.add_subparsers(dest="bench_command", required=True)
    engine = bench_sub.add_parser("engine", help="batched engine vs a sequential generate loop")
    from .bench import add_arguments, config_from_args
    from .bench import run as run_bench

    add_arguments(engine)
    engine.set_defaults(handler=lambda a: run_bench(config_from_args(_checked_bench_args(a))))


def _backend_name(text: str) -> str:
    """A registered backend name (``engine.backends.BACKENDS``; importing it loads no backend)."""
    from .backends.base import BACKENDS, resolve_registry_name

    try:
        return resolve_registry_name(text, BACKENDS, "backend")
    except KeyError as error:
        raise argparse.ArgumentTypeError(error.args[0]) from None


# ``bench engine``'s flags are declared in ``engine/bench.py`` with ``type=int``; checked here before
# any model loads (a 0 there ended in ZeroDivisionError, IndexError or an empty max()).
_BENCH_FLAG_TYPES = {
    "requests": positive_int,
    "max_new_tokens": positive_int,
    "batch_size": positive_int,
    "image_width": positive_int,
    "image_height": positive_int,
    "repeats": positive_int,
    "seed": non_negative_int,
}


def _checked_bench_args(args: argparse.Namespace) -> argparse.Namespace:
    for dest, check in _BENCH_FLAG_TYPES.items():
        try:
            check(str(getattr(args, dest)))
        except argparse.ArgumentTypeError as error:
            raise CommandInputError(f"--{dest.replace('_', '-')}: {error}") from None
    return args

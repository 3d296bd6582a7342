"""``unilm-nav checkpoints list|show|make-tiny``: what the registry knows and what is on this disk."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class ListConfig:
    """``checkpoints list``: print every registry entry and whether its weights are local."""

    show_paths: bool = False


@dataclass(frozen=True)
class ShowConfig:
    """``checkpoints show``: what the engine makes of one checkpoint (a name, an id or a directory)."""

    model: str
    as_json: bool = False


@dataclass(frozen=True)
class MakeTinyConfig:
    """``checkpoints make-tiny``: write a random tiny checkpoint of a real architecture, or one shaped
    like a real checkpoint's directory (``like``: its tokenizer, template and configs, tiny weights)."""

    arch: str | None
    out: str
    like: str | None = None
    seed: int = 0
    thinking: bool = False
    size: str = "test"  # "test": the tests' ~0.5 M-parameter model; "default": the default model's sizes
    vision_pos_init: str | None = None  # None: the size's own (sincos for "default", normal for "test")


def run_list(cfg: ListConfig) -> list[dict]:
    from .registry import MODELS
    from .resolve import CheckpointError, locate

    rows = []
    for entry in MODELS.values():
        try:
            path, _ = locate(entry.name)
            present = str(path)
        except CheckpointError:
            present = ""
        rows.append(
            {
                "name": entry.name,
                "hf_id": entry.hf_id,
                "arch": entry.arch,
                "grammar": entry.grammar,
                "thinking": entry.thinking,
                "local": present,
            }
        )
    width = max(len(r["name"]) for r in rows)
    print(f"{'name':<{width}}  {'hf id':<30}  {'arch':<12}  {'grammar':<12}  think  local")
    for r in rows:
        where = (r["local"] if cfg.show_paths else "yes") if r["local"] else "no"
        think = "yes" if r["thinking"] else "no"
        print(
            f"{r['name']:<{width}}  {r['hf_id']:<30}  {r['arch']:<12}  {r['grammar']:<12}  {think:<5}  {where}"
        )
    return rows


def show_checkpoint(cfg: ShowConfig) -> dict:
    """The resolved checkpoint as a dict (what ``show`` prints); raises ``CheckpointError``."""
    from .resolve import resolve_checkpoint

    resolved = resolve_checkpoint(cfg.model, allow_pickle=True)
    generation_file = resolved.path / "generation_config.json"
    own = json.loads(generation_file.read_text()) if generation_file.exists() else {}
    return {
        "path": str(resolved.path),
        "arch": resolved.arch,
        "registry_name": resolved.entry.name if resolved.entry else None,
        "hf_id": resolved.entry.hf_id if resolved.entry else None,
        "recognised_by": resolved.recognised_by,
        "grammar": resolved.grammar,
        "thinking": resolved.thinking,
        "min_pixels": resolved.min_pixels,
        "max_pixels": resolved.max_pixels,
        "generation_suffix": resolved.generation_suffix,
        "weight_files": list(resolved.weight_files),
        # shown so the user sees what is *not* applied: the engine states every setting itself
        "ignored_generation_config": {
            k: v
            for k, v in own.items()
            if k not in ("eos_token_id", "pad_token_id", "bos_token_id", "transformers_version")
        },
    }


def run_show(cfg: ShowConfig) -> int:
    import sys

    from .resolve import CheckpointError

    try:
        facts = show_checkpoint(cfg)
    except CheckpointError as error:
        print(f"unilm-nav checkpoints show: {error}", file=sys.stderr)
        return 2
    if cfg.as_json:
        print(json.dumps(facts, indent=2))
    else:
        width = max(len(k) for k in facts)
        for key, value in facts.items():
            print(f"{key:<{width}}  {value if not isinstance(value, (dict, list)) else json.dumps(value)}")
    return 0


def _not_a_folder(flag: str, text: str, may_be_missing: bool) -> str | None:
    """Why ``text`` cannot be the folder ``flag`` names (a file, inside a file, missing), else ``None``."""
    path = Path(text)
    existing = next((p for p in (path, *path.parents) if p.exists()), None)
    if existing is not None and not existing.is_dir():
        where = "is" if existing == path else f"is inside {existing}, which is"
        return f"{flag} {text}: {where} a file, not a folder"
    if existing != path and not may_be_missing:
        return f"{flag} {text}: no such folder"
    return None


def run_make_tiny(cfg: MakeTinyConfig) -> Path | int:
    from dataclasses import asdict

    from .tiny import EMBEDDED_TINY_CONFIG, TinyConfig, make_tiny_checkpoint

    refused = _not_a_folder("--out", cfg.out, may_be_missing=True) or (
        cfg.like and _not_a_folder("--like", cfg.like, may_be_missing=False)
    )
    if refused:
        import sys

        print(f"unilm-nav checkpoints make-tiny: {refused}", file=sys.stderr)
        return 2
    if cfg.like:
        import sys

        if cfg.thinking or cfg.size != "test" or cfg.vision_pos_init:
            print(
                "unilm-nav checkpoints make-tiny: --thinking, --size and --vision-pos-init go with --arch; "
                "with --like the source directory decides them",
                file=sys.stderr,
            )
            return 2

        from .tiny_like import TinyLikeConfig, TinyLikeError, make_tiny_like

        try:
            out = make_tiny_like(cfg.like, cfg.out, TinyLikeConfig(seed=cfg.seed))
        except TinyLikeError as error:
            print(f"unilm-nav checkpoints make-tiny: {error}", file=sys.stderr)
            return 2
        print(f"wrote a random-weight checkpoint shaped like {cfg.like} to {out}")
        return out

    sizes = asdict(EMBEDDED_TINY_CONFIG) if cfg.size == "default" else {}
    tiny = TinyConfig(
        **{
            **sizes,
            "arch": cfg.arch,
            "seed": cfg.seed,
            "thinking": cfg.thinking,
            "vision_pos_init": cfg.vision_pos_init or sizes.get("vision_pos_init", "normal"),
        }
    )
    out = make_tiny_checkpoint(cfg.out, tiny)
    print(f"wrote tiny {cfg.arch} checkpoint to {out}")
    return out


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "checkpoints", help="list the model registry; show a checkpoint; build tiny random-weight checkpoints"
    )
    sub = parser.add_subparsers(dest="checkpoints_command", required=True)
    listing = sub.add_parser("list", help="registry entries and which are present locally")
    listing.add_argument("--paths", action="store_true", help="print where each local checkpoint is")
    listing.set_defaults(handler=lambda a: run_list(ListConfig(show_paths=a.paths)))
    show = sub.add_parser(
        "show",
        help="what the engine makes of a checkpoint: entry, grammar, budget, suffix, "
        "and how a directory was recognised",
    )
    show.add_argument("model", help="a registry name, a Hugging Face id in the local cache, or a directory")
    show.add_argument("--json", action="store_true", help="print JSON")
    show.set_defaults(handler=lambda a: run_show(ShowConfig(model=a.model, as_json=a.json)))
    tiny = sub.add_parser(
        "make-tiny",
        help="write a randomly initialised tiny checkpoint (of an architecture, or "
        "shaped like a real checkpoint's directory with --like)",
    )
    kind = tiny.add_mutually_exclusive_group(required=True)
    kind.add_argument(
        "--arch", choices=["qwen3_vl", "qwen2_5_vl"], help="our own tiny tokenizer and template"
    )
    kind.add_argument(
        "--like",
        metavar="DIR",
        help="a real checkpoint's directory (weights not needed: hf download ID --exclude '*.safetensors'); "
        "its tokenizer, chat template, preprocessor and generation config are copied verbatim and "
        "its config.json shrunk",
    )
    tiny.add_argument("--out", required=True)
    tiny.add_argument("--seed", type=int, default=0)
    tiny.add_argument("--thinking", action="store_true", help="chat template opens <think> (Thinking model)")
    tiny.add_argument(
        "--size",
        choices=["test", "default"],
        default="test",
        help="test: the tests' tiny sizes; default: the embedded default model's sizes",
    )
    tiny.add_argument(
        "--vision-pos-init",
        choices=["normal", "sincos"],
        default=None,
        help="vision position table: the architecture's init or a 2-D sine-cosine code "
        "(default: sincos for --size default, as the recipe; normal for --size test)",
    )
    tiny.set_defaults(
        handler=lambda a: run_make_tiny(
            MakeTinyConfig(
                arch=a.arch,
                out=a.out,
                like=a.like,
                seed=a.seed,
                thinking=a.thinking,
                size=a.size,
                vision_pos_init=a.vision_pos_init,
            )
        )
    )

"""A random-weight, shrunk copy of a real checkpoint: its tokenizer, template and configs, tiny weights.

Why: a user's real checkpoint (or its files without weights: ``hf download ... --exclude
"*.safetensors"``) is what the engine must serve, and our own tiny checkpoints (``checkpoints.tiny``)
carry a tokenizer and a template of our own. This module keeps every non-weight file of the source
verbatim (tokenizer at the full 151k vocabulary, chat template, preprocessor, generation config) and
writes a ``config.json`` of the *same structure*: the same keys, token ids, vocabulary size, rope
settings and patch geometry, with only the widths and depths shrunk. The result loads through
exactly the code path of the real checkpoint, so prompt, input, grammar and sampling behaviour can be
checked on it without the weights (``docs/real_checkpoints.md``).
"""

from __future__ import annotations

import copy
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from unilm_nav.errors import UserError

# Files that carry weights or executable code: never copied.
_SKIPPED_SUFFIXES = (".safetensors", ".bin", ".pt", ".pth", ".gguf", ".py", ".pyc")
_SKIPPED_NAMES = ("config.json", "model.safetensors.index.json", "pytorch_model.bin.index.json", "README.md")
LIKE_ARCHES = ("qwen3_vl", "qwen2_5_vl")


class TinyLikeError(UserError, ValueError):
    """The source directory cannot be shrunk; the message names the file and field."""


@dataclass(frozen=True)
class TinyLikeConfig:
    """Sizes of the shrunk model (about 10 M parameters at a 151k vocabulary, most of them embeddings).

    ``init_range`` replaces the config's ``initializer_range`` for the random init only (the written
    config keeps the real value): at 0.02 a random model repeats one token whatever its input, which
    would make parity tests unable to fail.
    """

    seed: int = 0
    text_hidden: int = 64
    text_layers: int = 2
    text_heads: int = 2
    text_kv_heads: int = 1
    text_intermediate: int = 128
    vision_hidden: int = 64
    vision_layers: int = 2
    vision_heads: int = 2
    vision_intermediate: int = 128
    init_range: float = 0.5


def _read_config(source: Path) -> dict:
    path = source / "config.json"
    try:
        config = json.loads(path.read_text())
    except FileNotFoundError:
        raise TinyLikeError(
            f"{path} is missing: --like needs a checkpoint directory with config.json"
        ) from None
    except json.JSONDecodeError as error:
        raise TinyLikeError(f"{path} is not valid JSON: {error}") from None
    if config.get("model_type") not in LIKE_ARCHES:
        raise TinyLikeError(
            f"{path}: model_type {config.get('model_type')!r} cannot be shrunk; "
            f"supported: {', '.join(LIKE_ARCHES)}"
        )
    for name in ("tokenizer.json", "tokenizer_config.json", "preprocessor_config.json"):
        if not (source / name).exists():
            raise TinyLikeError(
                f"{source / name} is missing: --like copies the real tokenizer and preprocessor"
            )
    return config


def _rescaled_indexes(indexes: list[int], old_depth: int, new_depth: int) -> list[int]:
    """Layer indexes (deepstack, full attention) at the same relative depths in a shallower tower."""
    scaled = sorted({min(new_depth - 1, (i * new_depth) // max(old_depth, 1)) for i in indexes})
    return scaled or [new_depth - 1]


def _rescaled_section(section: list[int], half_head_dim: int) -> list[int]:
    """An M-RoPE (t, h, w) section with the real proportions, summing to the new head_dim / 2."""
    total = sum(section)
    scaled = [max(1, (s * half_head_dim) // total) for s in section]
    scaled[0] += half_head_dim - sum(scaled)
    return scaled


def _shrink_text(text: dict, cfg: TinyLikeConfig) -> None:
    head_dim = cfg.text_hidden // cfg.text_heads
    text.update(
        hidden_size=cfg.text_hidden,
        intermediate_size=cfg.text_intermediate,
        num_hidden_layers=cfg.text_layers,
        num_attention_heads=cfg.text_heads,
        num_key_value_heads=cfg.text_kv_heads,
    )
    if "head_dim" in text:
        text["head_dim"] = head_dim
    if "max_window_layers" in text:
        text["max_window_layers"] = cfg.text_layers
    for key in ("rope_scaling", "rope_parameters"):
        rope = text.get(key)
        if isinstance(rope, dict) and "mrope_section" in rope:
            rope["mrope_section"] = _rescaled_section(list(rope["mrope_section"]), head_dim // 2)


def _shrink_vision(vision: dict, text_hidden: int, cfg: TinyLikeConfig) -> None:
    old_depth = int(vision.get("depth", cfg.vision_layers))
    vision.update(
        depth=cfg.vision_layers,
        hidden_size=cfg.vision_hidden,
        intermediate_size=cfg.vision_intermediate,
        num_heads=cfg.vision_heads,
        out_hidden_size=text_hidden,
    )
    for key in ("deepstack_visual_indexes", "fullatt_block_indexes"):
        if key in vision:
            vision[key] = _rescaled_indexes(list(vision[key]), old_depth, cfg.vision_layers)


def shrunk_config(config: dict, cfg: TinyLikeConfig) -> dict:
    """``config`` with the same keys and ids, the widths and depths of ``cfg``.

    Qwen3-VL nests the language model under ``text_config``; Qwen2.5-VL's published config keeps it
    flat at the top level (both forms are kept as they are)."""
    shrunk = copy.deepcopy(config)
    text = shrunk["text_config"] if isinstance(shrunk.get("text_config"), dict) else shrunk
    _shrink_text(text, cfg)
    if not isinstance(shrunk.get("vision_config"), dict):
        raise TinyLikeError("config.json: vision_config is missing; a vision-language checkpoint needs one")
    _shrink_vision(shrunk["vision_config"], cfg.text_hidden, cfg)
    if text is shrunk and isinstance(shrunk.get("text_config"), dict):
        _shrink_text(shrunk["text_config"], cfg)
    return shrunk


def _copy_non_weight_files(source: Path, out: Path) -> list[str]:
    copied = []
    for path in sorted(source.iterdir()):
        if not path.is_file() or path.name in _SKIPPED_NAMES or path.name.endswith(_SKIPPED_SUFFIXES):
            continue
        shutil.copyfile(path, out / path.name)
        copied.append(path.name)
    return copied


def make_tiny_like(
    source_dir: str | Path, out_dir: str | Path, cfg: TinyLikeConfig = TinyLikeConfig()
) -> Path:
    """Write a random-weight checkpoint shaped like ``source_dir`` (a real checkpoint's directory) to ``out_dir``."""
    import torch
    import transformers
    from transformers import AutoConfig

    from .registry import MODEL_CLASSES

    source, out = Path(source_dir).expanduser(), Path(out_dir).expanduser()
    config = _read_config(source)
    if out.resolve() == source.resolve():
        raise TinyLikeError(f"--out {out} is the --like directory itself; choose another folder")
    out.mkdir(parents=True, exist_ok=True)
    shrunk = shrunk_config(config, cfg)
    (out / "config.json").write_text(json.dumps(shrunk, indent=2) + "\n")
    model_config = AutoConfig.from_pretrained(out, local_files_only=True)
    for sub in (
        model_config,
        getattr(model_config, "text_config", None),
        getattr(model_config, "vision_config", None),
    ):
        if sub is not None and hasattr(sub, "initializer_range"):
            sub.initializer_range = cfg.init_range
    torch.manual_seed(cfg.seed)
    model = getattr(transformers, MODEL_CLASSES[config["model_type"]])(model_config).eval()
    model.save_pretrained(out, safe_serialization=True)
    copied = _copy_non_weight_files(source, out)
    (out / "config.json").write_text(json.dumps(shrunk, indent=2) + "\n")  # the real structure, not a re-save
    if "generation_config.json" not in copied and (out / "generation_config.json").exists():
        (out / "generation_config.json").unlink()  # save_pretrained's own, which the source did not have
    parameters = sum(p.numel() for p in model.parameters())
    (out / "README.md").write_text(
        f"# Random weights shaped like {source.name}\n\n"
        f"Written by `unilm-nav checkpoints make-tiny --like {source}` (seed {cfg.seed}): the source's tokenizer, "
        f"chat template, preprocessor and generation config verbatim ({', '.join(copied)}), its config.json "
        f"with widths and depths shrunk ({parameters:,} parameters). For tests only: it answers noise.\n"
    )
    return out

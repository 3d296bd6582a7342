"""What a run hands the engine: an adapter folder, or a full checkpoint folder the engine loads as is.

- LoRA → ``OUT/adapter/``: peft's ``adapter_config.json`` + ``adapter_model.safetensors``, and beside
  them the resolved ``tune_config.json`` and ``data_manifest.json``. Serve with ``--adapter``.
- Full tuning, or ``unilm-nav tune merge`` → a checkpoint folder: weights (safetensors), config,
  processor, tokenizer and chat template, and ``unilm_nav.json`` copied from the base (answer grammar,
  Thinking flag, registry name) with a ``tuned_from`` note. Serve with ``--model``.

A merged folder without the processor files loads in transformers but not in the engine, and
without ``unilm_nav.json`` it would fall back to the architecture's default grammar (wrong for
RoboBrain), which is why both are always written.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

TUNE_CONFIG = "tune_config.json"
DATA_MANIFEST = "data_manifest.json"
METADATA_FILE = "unilm_nav.json"
_NOT_COPIED = (".safetensors", ".bin", ".pt", ".index.json")


def checkpoint_metadata(checkpoint, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The base's ``unilm_nav.json`` (or what the engine resolved for it), plus ``extra``."""
    source = Path(checkpoint.path) / METADATA_FILE
    metadata = json.loads(source.read_text()) if source.exists() else {}
    metadata.setdefault("grammar", checkpoint.grammar)
    metadata.setdefault("thinking", checkpoint.thinking)
    if checkpoint.entry is not None:
        metadata.setdefault("registry_name", checkpoint.entry.name)
    metadata.update(extra or {})
    return metadata


def write_checkpoint_dir(
    model,
    processor,
    checkpoint,
    out: str | Path,
    extra: dict[str, Any] | None = None,
    state_dict: dict | None = None,
) -> Path:
    """Save ``model`` (a plain transformers model) as a complete engine checkpoint folder.

    ``state_dict`` is the gathered full state when the model was sharded (FSDP / ZeRO-3).
    """
    target = Path(out)
    target.mkdir(parents=True, exist_ok=True)
    model.save_pretrained(target, state_dict=state_dict, safe_serialization=True)
    processor.save_pretrained(target)
    for source in Path(checkpoint.path).iterdir():  # anything else the base ships (e.g. a README)
        if source.is_file() and not source.name.endswith(_NOT_COPIED) and not (target / source.name).exists():
            shutil.copy2(source, target / source.name)
    (target / METADATA_FILE).write_text(json.dumps(checkpoint_metadata(checkpoint, extra), indent=2) + "\n")
    return target


def write_run_files(folder: str | Path, config_json: str, manifest: dict[str, Any]) -> None:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / TUNE_CONFIG).write_text(config_json + "\n")
    (folder / DATA_MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")


def save_adapter(peft_model, folder: str | Path, state_dict: dict | None = None) -> Path:
    """peft's own format, safetensors; the engine validates it on load (``engine.adapters``).

    ``state_dict`` is the gathered full state under FSDP / ZeRO-3 (peft picks the adapter keys from it).
    """
    folder = Path(folder)
    peft_model.save_pretrained(folder, state_dict=state_dict, safe_serialization=True)
    return folder


@dataclass(frozen=True)
class MergeConfig:
    """``unilm-nav tune merge ADAPTER --out DIR``; ``base`` defaults to the model the adapter was tuned on."""

    adapter: str
    out: str
    base: str | None = None
    dtype: str = "float32"


def adapter_base(adapter_dir: str | Path) -> str:
    """The base model an adapter was tuned on: our ``tune_config.json``, else peft's config."""
    folder = Path(adapter_dir)
    if (folder / TUNE_CONFIG).exists():
        model = json.loads((folder / TUNE_CONFIG).read_text()).get("base_checkpoint") or ""
        if model:
            return model
    config = folder / "adapter_config.json"
    if config.exists():
        base = json.loads(config.read_text()).get("base_model_name_or_path")
        if base:
            return base
    raise ValueError(f"{folder}: cannot tell which base model this adapter belongs to; pass --base")


def run_merge(cfg: MergeConfig) -> Path:
    """Fold the adapter into its base and write a full engine checkpoint to ``cfg.out``."""
    from unilm_nav.checkpoints.resolve import resolve_checkpoint
    from unilm_nav.engine.adapters import attach_adapter

    from .engine_view import load_processor
    from .model import load_base_model

    checkpoint = resolve_checkpoint(cfg.base or adapter_base(cfg.adapter))
    model = load_base_model(checkpoint, dtype=cfg.dtype)
    merged = attach_adapter(model, cfg.adapter, merge=True)
    extra = {
        "tuned_from": {
            "base": str(checkpoint.path),
            "adapter": str(Path(cfg.adapter).resolve()),
            "method": "lora-merged",
        }
    }
    out = write_checkpoint_dir(merged, load_processor(checkpoint), checkpoint, cfg.out, extra)
    for name in (TUNE_CONFIG, DATA_MANIFEST):
        if (Path(cfg.adapter) / name).exists():
            shutil.copy2(Path(cfg.adapter) / name, out / name)
    print(f"merged {cfg.adapter} into {checkpoint.path} -> {out}")
    return out

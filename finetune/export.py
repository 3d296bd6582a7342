"""What a run hands the engine: an adapter folder, or a full checkpoint folder the engine loads as is.

- LoRA → ``OUT/adapter/``: peft's ``adapter_config.json`` + ``adapter_model.safetensors``, and beside
  them the run record ``tune_config.json``, ``data_manifest.json`` and a filled model card
  (``README.md``, ``finetune.model_cards``; peft's unfilled template is replaced). Serve with ``--adapter``.
- Full tuning, or ``unilm-nav tune merge`` → a checkpoint folder: weights (safetensors), config,
  processor, tokenizer and chat template, its own model card, and ``unilm_nav.json`` (``engine_metadata``).

A merged folder without the processor files loads in transformers but not in the engine, and
without ``unilm_nav.json`` it would fall back to the architecture's default grammar (wrong for
RoboBrain), which is why both are always written. ``unilm_nav.json`` states what the engine resolved
for the base (grammar, Thinking flag, pixel budget, generation suffix) instead of copying the base's
file: a tuned model is not the base, so it must not claim the base's ``registry_name`` (nor its
``recommended`` settings, measured on the base), and stating the settings keeps them without the name.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .model_cards import adapter_card, checkpoint_card, read_run_record

TUNE_CONFIG = "tune_config.json"
DATA_MANIFEST = "data_manifest.json"
METADATA_FILE = "unilm_nav.json"
MODEL_CARD = "README.md"
_NOT_COPIED = (".safetensors", ".bin", ".pt", ".index.json")
# The base's own description and run files: a tuned folder writes its own (or none).
_BASE_ONLY = (MODEL_CARD, TUNE_CONFIG, DATA_MANIFEST, METADATA_FILE, "summary.json")


def engine_metadata(checkpoint, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """``unilm_nav.json`` of a checkpoint derived from ``checkpoint``: the settings the engine resolved
    for the base, its ``pointer_head`` if it names one, and ``extra`` (``tuned_from``, a new head).
    Never the base's ``registry_name``, ``recommended`` or recipe notes (the module docstring)."""
    metadata: dict[str, Any] = {
        "grammar": checkpoint.grammar,
        "thinking": checkpoint.thinking,
        "generation_suffix": checkpoint.generation_suffix,
    }
    for key in ("min_pixels", "max_pixels"):
        if getattr(checkpoint, key, None):
            metadata[key] = getattr(checkpoint, key)
    source = Path(checkpoint.path) / METADATA_FILE
    base = json.loads(source.read_text()) if source.exists() else {}
    if isinstance(base, dict) and "pointer_head" in base:
        metadata["pointer_head"] = base["pointer_head"]
    metadata.update(extra or {})
    return metadata


def base_facts(checkpoint) -> dict[str, Any]:
    """How a run record and a card name the base: its folder, and its registry name and id when known."""
    entry = checkpoint.entry
    return {
        "base_checkpoint": str(checkpoint.path),
        "base_registry_name": entry.name if entry is not None else None,
        "base_hf_id": entry.hf_id if entry is not None and not entry.embedded else None,
    }


def write_checkpoint_dir(
    model,
    processor,
    checkpoint,
    out: str | Path,
    extra: dict[str, Any] | None = None,
    state_dict: dict | None = None,
) -> Path:
    """Save ``model`` (a plain transformers model) as a complete engine checkpoint folder.

    ``state_dict`` is the gathered full state when the model was sharded (FSDP / ZeRO-3). The base's
    other files (generation config, chat template) are copied; its card and run files are not.
    """
    target = Path(out)
    target.mkdir(parents=True, exist_ok=True)
    model.save_pretrained(target, state_dict=state_dict, safe_serialization=True)
    processor.save_pretrained(target)
    for source in Path(checkpoint.path).iterdir():
        if (
            source.is_file()
            and not source.name.endswith(_NOT_COPIED)
            and source.name not in _BASE_ONLY
            and not (target / source.name).exists()
        ):
            shutil.copy2(source, target / source.name)
    (target / METADATA_FILE).write_text(json.dumps(engine_metadata(checkpoint, extra), indent=2) + "\n")
    return target


def write_run_files(folder: str | Path, record: dict[str, Any], manifest: dict[str, Any]) -> None:
    """``tune_config.json`` (the run record) and ``data_manifest.json`` beside an export."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / TUNE_CONFIG).write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
    (folder / DATA_MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")


def write_card(folder: str | Path, adapter: str | None = None, dtype: str | None = None) -> Path:
    """The folder's ``README.md`` from its own ``tune_config.json`` and ``data_manifest.json``: an adapter's
    card for a peft folder, else a checkpoint's (a merge when ``adapter`` is given)."""
    folder = Path(folder)
    record, manifest, digest = read_run_record(folder)
    if (folder / "adapter_config.json").exists() and adapter is None:
        text = adapter_card(record, manifest, digest, folder)
    else:
        text = checkpoint_card(record, manifest, digest, folder, adapter=adapter, dtype=dtype)
    (folder / MODEL_CARD).write_text(text)
    return folder / MODEL_CARD


def save_adapter(peft_model, folder: str | Path, state_dict: dict | None = None) -> Path:
    """peft's own format, safetensors; the engine validates it on load (``engine.adapters``).

    ``state_dict`` is the gathered full state under FSDP / ZeRO-3 (peft picks the adapter keys from it).
    peft's template ``README.md`` is replaced by ``write_card`` once the run record is beside it.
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


def _check_merge_target(out: Path, checkpoint_path: Path, adapter: Path) -> None:
    """Refuse to write the merge over its own base or adapter (the result would destroy an input)."""
    for what, folder in (("base model", checkpoint_path), ("adapter", adapter)):
        if out.resolve() == folder.resolve():
            raise ValueError(f"--out {out} is the {what} folder; merge into a new folder")


def _merged_model_metadata(record: dict) -> dict:
    """What the adapter run's auxiliary losses asked ``unilm_nav.json`` to hold (the record's
    ``model_metadata``; the base's ``pointer_head`` is kept by ``engine_metadata``), as a full export
    does. A record from before the plug-ins names its pointer head in its ``tune.pointer`` section."""
    if isinstance(record.get("model_metadata"), dict):
        return dict(record["model_metadata"])
    legacy = (record.get("tune") or {}).get("pointer") or {}
    if float(legacy.get("weight", 0.0) or 0.0) > 0:
        return {"pointer_head": {"layer": int(legacy.get("layer", -2)), "head": int(legacy.get("head", 0))}}
    return {}


def run_merge(cfg: MergeConfig) -> Path:
    """Fold the adapter into its base and write a full engine checkpoint, with its own card, to ``cfg.out``."""
    from unilm_nav.checkpoints.resolve import resolve_checkpoint
    from unilm_nav.engine.adapters import attach_adapter

    from .engine_view import load_processor
    from .model import load_base_model

    adapter, out = Path(cfg.adapter), Path(cfg.out)
    checkpoint = resolve_checkpoint(cfg.base or adapter_base(adapter))
    _check_merge_target(out, checkpoint.path, adapter)
    record, _, _ = read_run_record(adapter)
    model = load_base_model(checkpoint, dtype=cfg.dtype)
    merged = attach_adapter(model, str(adapter), merge=True)
    facts = base_facts(checkpoint)
    extra = {
        "tuned_from": {
            "base": str(checkpoint.path),
            "base_registry_name": facts["base_registry_name"],
            "adapter": str(adapter.resolve()),
            "method": "lora-merged",
            "dtype": cfg.dtype,
            "step": record.get("step"),
        },
        **_merged_model_metadata(record),
    }
    write_checkpoint_dir(merged, load_processor(checkpoint), checkpoint, out, extra)
    for name in (TUNE_CONFIG, DATA_MANIFEST):
        if (adapter / name).exists():
            shutil.copy2(adapter / name, out / name)
    if record:  # the base actually merged into (``--base`` may differ from the one it was tuned on)
        (out / TUNE_CONFIG).write_text(json.dumps({**record, **facts}, indent=2, sort_keys=True) + "\n")
    write_card(out, adapter=str(adapter), dtype=cfg.dtype)
    print(
        f"tune merge: wrote {out} (base {checkpoint.path} + adapter {adapter}, {cfg.dtype}); "
        f"serve it with --model {out}"
    )
    return out

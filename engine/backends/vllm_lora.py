"""Inspect a PEFT LoRA adapter before handing it to vLLM, so that a bad one fails at load, by name.

vLLM serves LoRA weights next to the base model (``LoRARequest``) instead of merging them, and it
is stricter than peft: it needs ``max_lora_rank`` at start-up (one of a fixed set of ranks), it
does not take fully trained modules (peft's ``modules_to_save``) and it applies adapters on the
vision tower only when the installed version and model support it and it is switched on. We read
the adapter's config and the names of its tensors (the safetensors header alone, no torch), so
these cases are decided here, with an error that names the file, the keys and the way out.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

from .base import BackendError

# Key fragments of the vision encoder and its merger/projector in Qwen2.5-VL and Qwen3-VL checkpoints.
VISION_KEY_MARKERS = ("visual.", "vision_tower", "vision_model", "merger.", "deepstack_merger")
MERGE_HINT = (
    "merge it into the base model instead (`unilm-nav tune merge`) and serve the merged checkpoint "
    "with --model"
)


@dataclass(frozen=True)
class AdapterInfo:
    """What vLLM needs to know about an adapter directory."""

    path: Path
    rank: int
    lora_keys: tuple[str, ...]
    vision_keys: tuple[str, ...]
    full_weight_keys: tuple[str, ...]

    @property
    def touches_vision(self) -> bool:
        return bool(self.vision_keys)


def safetensors_keys(path: Path) -> list[str]:
    """Tensor names in a ``.safetensors`` file, read from its JSON header (8-byte length prefix)."""
    with open(path, "rb") as handle:
        (length,) = struct.unpack("<Q", handle.read(8))
        if length > 100_000_000:
            raise BackendError(f"{path}: not a safetensors file (header length {length})")
        header = json.loads(handle.read(length))
    return sorted(key for key in header if key != "__metadata__")


def inspect_adapter(adapter: str | Path) -> AdapterInfo:
    """Read ``adapter_config.json`` and the tensor names of ``adapter_model.safetensors``."""
    path = Path(adapter).expanduser()
    config_file = path / "adapter_config.json"
    weights = path / "adapter_model.safetensors"
    if not config_file.is_file():
        raise BackendError(f"adapter {path}: no adapter_config.json (expected a peft LoRA adapter directory)")
    if not weights.is_file():
        pickled = path / "adapter_model.bin"
        hint = " (only adapter_model.bin: convert it to safetensors)" if pickled.exists() else ""
        raise BackendError(f"adapter {path}: no adapter_model.safetensors{hint}")
    config = json.loads(config_file.read_text())
    if config.get("peft_type", "LORA") != "LORA":
        raise BackendError(
            f"{config_file}: peft_type {config.get('peft_type')!r}; vLLM serves only LORA adapters"
        )
    rank = int(config.get("r", 0))
    if rank <= 0:
        raise BackendError(
            f"{config_file}: field r = {config.get('r')!r}; a LoRA rank must be a positive integer"
        )
    keys = safetensors_keys(weights)
    lora = tuple(k for k in keys if ".lora_A." in k or ".lora_B." in k or ".lora_embedding_" in k)
    full = tuple(k for k in keys if k not in lora)
    vision = tuple(k for k in lora if any(marker in k for marker in VISION_KEY_MARKERS))
    return AdapterInfo(path=path, rank=rank, lora_keys=lora, vision_keys=vision, full_weight_keys=full)


def check_servable(info: AdapterInfo, vision_lora_supported: bool) -> None:
    """Raise ``BackendError`` if vLLM cannot serve this adapter exactly as peft would apply it."""
    if info.full_weight_keys:
        raise BackendError(
            f"adapter {info.path} also holds fully trained weights ({', '.join(info.full_weight_keys[:3])}"
            f"{', ...' if len(info.full_weight_keys) > 3 else ''}; peft's modules_to_save), which vLLM's "
            f"LoRA serving ignores; {MERGE_HINT}"
        )
    if not info.lora_keys:
        raise BackendError(f"adapter {info.path}: adapter_model.safetensors holds no lora_A/lora_B tensors")
    if info.touches_vision and not vision_lora_supported:
        raise BackendError(
            f"adapter {info.path} adapts the vision tower ({len(info.vision_keys)} tensors, e.g. "
            f"{info.vision_keys[0]}), and the installed vLLM cannot apply LoRA there for this model; {MERGE_HINT}"
        )


def lora_rank_slot(rank: int, allowed: tuple[int, ...]) -> int:
    """The smallest ``max_lora_rank`` vLLM accepts that holds ``rank`` (vLLM pads smaller ranks)."""
    fitting = [r for r in sorted(allowed) if r >= rank]
    if not fitting:
        raise BackendError(f"LoRA rank {rank} exceeds the largest rank vLLM serves ({max(allowed)})")
    return fitting[0]

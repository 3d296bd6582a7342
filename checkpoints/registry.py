"""The model registry: one entry per supported checkpoint, with what the engine must know about it.

An entry says which architecture the checkpoint is, which answer grammar it speaks natively (and so
which coordinate convention), whether it is a Thinking model, its reference sampling settings and a
default pixel budget. Entries are data; loading code dispatches on the checkpoint's ``config.json``,
never on the entry name or path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from unilm_nav.engine.types import SamplingParams


@dataclass(frozen=True)
class ModelEntry:
    """A supported checkpoint.

    ``grammar`` is an ``engine.formats`` registry name; ``arch`` the ``config.json`` ``model_type``;
    ``max_pixels`` the default budget per image (resized width*height).
    """

    name: str
    hf_id: str
    arch: str
    grammar: str
    thinking: bool = False
    params_b: float = 0.0
    sampling: SamplingParams = field(default_factory=SamplingParams)
    min_pixels: int = 64 * 32 * 32
    max_pixels: int = 1280 * 32 * 32
    notes: str = ""
    embedded: str = ""  # a folder shipped inside this package (``checkpoints/<embedded>``), not downloaded


EMBEDDED_ROOT = Path(__file__).resolve().parent
DEFAULT_MODEL = "unilm-nav-tiny"  # the embedded default backend (see checkpoints/unilm-nav-tiny/README.md)


# Qwen3-VL model cards: Instruct top_p 0.8, top_k 20, temperature 0.7; Thinking top_p 0.95, top_k 20,
# temperature 1.0. The engine defaults to greedy; these are the reference settings for sampling.
_INSTRUCT = SamplingParams(temperature=0.7, top_p=0.8, top_k=20, max_new_tokens=256)
_THINKING = SamplingParams(temperature=1.0, top_p=0.95, top_k=20, max_new_tokens=256, thinking_budget=2048)
_QWEN25 = SamplingParams(temperature=0.7, top_p=0.8, top_k=20, max_new_tokens=256)

_Q3_PIXELS = dict(min_pixels=64 * 32 * 32, max_pixels=1280 * 32 * 32)
_Q25_PIXELS = dict(min_pixels=64 * 28 * 28, max_pixels=1280 * 28 * 28)


def _qwen3_vl_entries() -> list[ModelEntry]:
    entries = []
    for size, params in (("2B", 2.1), ("4B", 4.4), ("8B", 8.8), ("32B", 33.4)):
        for variant, thinking in (("Instruct", False), ("Thinking", True)):
            entries.append(
                ModelEntry(
                    name=f"qwen3-vl-{size.lower()}-{variant.lower()}",
                    hf_id=f"Qwen/Qwen3-VL-{size}-{variant}",
                    arch="qwen3_vl",
                    grammar="qwen3-vl",
                    thinking=thinking,
                    params_b=params,
                    sampling=_THINKING if thinking else _INSTRUCT,
                    **_Q3_PIXELS,
                )
            )
    for size, params in (("30B-A3B", 31.1), ("235B-A22B", 236.0)):
        for variant, thinking in (("Instruct", False), ("Thinking", True)):
            entries.append(
                ModelEntry(
                    name=f"qwen3-vl-{size.lower()}-{variant.lower()}",
                    hf_id=f"Qwen/Qwen3-VL-{size}-{variant}",
                    arch="qwen3_vl_moe",
                    grammar="qwen3-vl",
                    thinking=thinking,
                    params_b=params,
                    sampling=_THINKING if thinking else _INSTRUCT,
                    notes="Mixture of experts; serve with vLLM tensor parallelism for 235B.",
                    **_Q3_PIXELS,
                )
            )
    return entries


MODELS: dict[str, ModelEntry] = {
    e.name: e
    for e in _qwen3_vl_entries()
    + [
        ModelEntry("robobrain2.0-7b", "BAAI/RoboBrain2.0-7B", "qwen2_5_vl", "robobrain2.0", params_b=8.3,
                   sampling=_QWEN25, notes="Qwen2.5-VL backbone; absolute pixels on the resized input.",
                   **_Q25_PIXELS),
        ModelEntry("robobrain2.5-4b", "BAAI/RoboBrain2.5-4B", "qwen3_vl", "robobrain2.5", params_b=4.4,
                   sampling=_INSTRUCT, notes="Qwen3-VL backbone; [(x, y)] tuples in 0-1000.", **_Q3_PIXELS),
        ModelEntry("robobrain2.5-8b", "BAAI/RoboBrain2.5-8B", "qwen3_vl", "robobrain2.5", params_b=8.8,
                   sampling=_INSTRUCT, notes="Qwen3-VL backbone; [(x, y)] tuples in 0-1000.", **_Q3_PIXELS),
        ModelEntry("qwen2.5-vl-3b-instruct", "Qwen/Qwen2.5-VL-3B-Instruct", "qwen2_5_vl", "qwen2.5-vl",
                   params_b=3.8, sampling=_QWEN25, **_Q25_PIXELS),
        # Our own: a small Qwen3-VL-architecture model trained from scratch with this kit
        # (checkpoints/default_model.py); the base, and the base + LoRA adapter merged (the default).
        *[ModelEntry(name, f"unilm-nav/{name}", "qwen3_vl", "qwen3-vl", params_b=0.003,
                     sampling=SamplingParams(max_new_tokens=96), min_pixels=32 * 32 * 4, max_pixels=224 * 320,
                     notes=note, embedded=name)
          for name, note in ((DEFAULT_MODEL, "Embedded default (base + LoRA on more scenes, merged); a demo model."),
                             (f"{DEFAULT_MODEL}-base", "The embedded default before its LoRA step."))],
        ModelEntry("qwen2.5-vl-7b-instruct", "Qwen/Qwen2.5-VL-7B-Instruct", "qwen2_5_vl", "qwen2.5-vl",
                   params_b=8.3, sampling=_QWEN25, **_Q25_PIXELS),
    ]
}

# The grammar a checkpoint without a registry entry or metadata file speaks, by architecture.
DEFAULT_GRAMMAR_BY_ARCH = {"qwen3_vl": "qwen3-vl", "qwen3_vl_moe": "qwen3-vl", "qwen2_5_vl": "qwen2.5-vl"}


def entry_by_hf_id(hf_id: str) -> ModelEntry | None:
    for entry in MODELS.values():
        if entry.hf_id.lower() == hf_id.lower():
            return entry
    return None

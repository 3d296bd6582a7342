"""The model registry: one entry per supported checkpoint, with what the engine must know about it.

An entry says which architecture the checkpoint is, which answer grammar it speaks natively (and so
which coordinate convention), whether it is a Thinking model, its reference sampling settings and a
default pixel budget. Entries are data; loading code dispatches on the checkpoint's ``config.json``,
never on the entry name or path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .sampling import SamplingParams

# architecture (config.json's model_type) -> the transformers class that loads it
MODEL_CLASSES = {
    "qwen3_vl": "Qwen3VLForConditionalGeneration",
    "qwen3_vl_moe": "Qwen3VLMoeForConditionalGeneration",
    "qwen2_5_vl": "Qwen2_5_VLForConditionalGeneration",
}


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
    # Text the model's official inference appends after the chat template's generation prompt
    # (RoboBrain 2.0 7B/32B with thinking off: "<think></think><answer>"); the engine sends it too.
    generation_suffix: str = ""


EMBEDDED_ROOT = Path(__file__).resolve().parent
DEFAULT_MODEL = "unilm-nav-tiny"  # the embedded default backend (see checkpoints/unilm-nav-tiny/README.md)


# Qwen3-VL model cards: Instruct top_p 0.8, top_k 20, temperature 0.7; Thinking top_p 0.95, top_k 20,
# temperature 1.0. The engine defaults to greedy; these are the reference settings for sampling.
_INSTRUCT = SamplingParams(temperature=0.7, top_p=0.8, top_k=20, max_new_tokens=256)
_THINKING = SamplingParams(temperature=1.0, top_p=0.95, top_k=20, max_new_tokens=256, thinking_budget=2048)
_QWEN25 = SamplingParams(temperature=0.7, top_p=0.8, top_k=20, max_new_tokens=256)

_Q3_PIXELS = dict(min_pixels=64 * 32 * 32, max_pixels=1280 * 32 * 32)
_Q25_PIXELS = dict(min_pixels=64 * 28 * 28, max_pixels=1280 * 28 * 28)
ROBOBRAIN2_0_NO_THINKING = "<think></think><answer>"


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
        # RoboBrain (FlagOpen/RoboBrain2.0 and RoboBrain2.5, inference.py): no system prompt, images then
        # text. 2.0 7B/32B append "<think></think><answer>" with thinking off (3B appends nothing);
        # 2.5 appends nothing. 2.5's 8B ships as two equal variants trained on NVIDIA (-NV) and
        # Moore-Threads (-MT) clusters.
        *[
            ModelEntry(
                f"robobrain2.0-{size.lower()}",
                f"BAAI/RoboBrain2.0-{size}",
                "qwen2_5_vl",
                "robobrain2.0",
                params_b=params,
                sampling=_QWEN25,
                generation_suffix=suffix,
                notes="Qwen2.5-VL backbone; absolute pixels on the resized input.",
                **_Q25_PIXELS,
            )
            for size, params, suffix in (
                ("3B", 3.8, ""),
                ("7B", 8.3, ROBOBRAIN2_0_NO_THINKING),
                ("32B", 33.5, ROBOBRAIN2_0_NO_THINKING),
            )
        ],
        *[
            ModelEntry(
                f"robobrain2.5-{size.lower()}",
                f"BAAI/RoboBrain2.5-{size}",
                "qwen3_vl",
                "robobrain2.5",
                params_b=params,
                sampling=_INSTRUCT,
                notes="Qwen3-VL backbone; [(x, y)] tuples in 0-1000.",
                **_Q3_PIXELS,
            )
            for size, params in (("4B", 4.4), ("8B-NV", 8.8), ("8B-MT", 8.8))
        ],
        ModelEntry(
            "qwen2.5-vl-3b-instruct",
            "Qwen/Qwen2.5-VL-3B-Instruct",
            "qwen2_5_vl",
            "qwen2.5-vl",
            params_b=3.8,
            sampling=_QWEN25,
            **_Q25_PIXELS,
        ),
        # Our own: a small Qwen3-VL-architecture model trained from scratch with this kit
        # (lab/default_model.py); the base, and the base + LoRA adapter merged (the default).
        *[
            ModelEntry(
                name,
                f"unilm-nav/{name}",
                "qwen3_vl",
                "qwen3-vl",
                params_b=0.003,
                sampling=SamplingParams(max_new_tokens=96),
                min_pixels=32 * 32 * 4,
                max_pixels=224 * 320,
                notes=note,
                embedded=name,
            )
            for name, note in (
                (DEFAULT_MODEL, "Embedded default (base + LoRA on more scenes, merged); a demo model."),
                (f"{DEFAULT_MODEL}-base", "The embedded default before its LoRA step."),
            )
        ],
        ModelEntry(
            "qwen2.5-vl-7b-instruct",
            "Qwen/Qwen2.5-VL-7B-Instruct",
            "qwen2_5_vl",
            "qwen2.5-vl",
            params_b=8.3,
            sampling=_QWEN25,
            **_Q25_PIXELS,
        ),
    ]
}

# The grammar a checkpoint without a registry entry or metadata file speaks, by architecture.
DEFAULT_GRAMMAR_BY_ARCH = {"qwen3_vl": "qwen3-vl", "qwen3_vl_moe": "qwen3-vl", "qwen2_5_vl": "qwen2.5-vl"}
# The pixel budget of such a checkpoint: the family's registry budget, so that the same weights get
# the same budget whether they are named or given as a directory (the processor's own maximum,
# 16,777,216 px for Qwen3-VL, is 13x the registry's and would be used otherwise).
DEFAULT_PIXELS_BY_ARCH = {"qwen3_vl": _Q3_PIXELS, "qwen3_vl_moe": _Q3_PIXELS, "qwen2_5_vl": _Q25_PIXELS}


def entry_by_hf_id(hf_id: str) -> ModelEntry | None:
    for entry in MODELS.values():
        if entry.hf_id.lower() == hf_id.lower():
            return entry
    return None


def entry_by_repo_name(name: str) -> ModelEntry | None:
    """The entry whose Hugging Face repository is called ``name`` (the part after the owner), or whose
    registry name is ``name``; case-insensitive. Why: ``hf download X --local-dir ~/models/<repo>``
    and the Hugging Face cache (``models--<owner>--<repo>``) both name the folder after the repo."""
    key = name.strip().lower()
    for entry in MODELS.values():
        if key in (entry.hf_id.split("/")[-1].lower(), entry.name.lower()):
            return entry
    return None

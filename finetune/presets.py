"""Named tuning presets, picked by name (a typo gets "did you mean"), then overridden field by field.

The real-checkpoint presets follow the usual LoRA recipe for Qwen-VL grounding: rank 16, alpha 32,
cosine decay, bf16, gradient checkpointing, an effective batch of 16, vision tower frozen; the
sizes differ only in what memory and model size ask for (each preset's comment says why). RoboBrain
2.5 is a Qwen3-VL of the same sizes, so its presets are the Qwen3-VL ones of its size with its own
default model. ``finetune.preset_choice`` picks one by the model's size when ``--preset`` is left out.
The tiny presets exist for tests: a random tiny model memorises a handful of answers with a high
learning rate (full tuning fastest; LoRA needs a high rank on such a small model). ``scratch-tiny``
trains a small model from random weights, all of it; the embedded default's recipe
(``lab/default_model.py``) runs it (and ``lora-default``) with the vision side frozen after
``vision_pretrain --objective code``, adding its pointer-attention loss (``lab/pointer_loss.py``).
Data workers are left to ``finetune.data_workers`` (``None``: from the CPU count), never a fixed number.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from unilm_nav.registry import lookup

from .config import AdapterConfig, DataConfig, LoopConfig, OptimConfig, TuneConfig


def _lora(lr: float, batch_size: int, grad_accum: int) -> dict:
    """The real-checkpoint LoRA recipe at one size: effective batch ``batch_size * grad_accum``."""
    return {
        "adapter": AdapterConfig(method="lora", r=16, alpha=32.0, dropout=0.05),
        "optim": OptimConfig(lr=lr, schedule="cosine", warmup_ratio=0.03, weight_decay=0.0),
        "loop": LoopConfig(
            batch_size=batch_size,
            grad_accum=grad_accum,
            epochs=2.0,
            precision="bf16",
            gradient_checkpointing=True,
            eval_every=200,
            eval_records=64,
            save_every=500,
            log_every=10,
        ),
        "data": DataConfig(cache=False, group_size=16),
    }


# 2B: a smaller model's LoRA moves its outputs less per step, so it takes the common LoRA rate of
# 2e-4, and its activations are small enough for batch 8 x 2 on a 24 GB card (docs/finetune.md, memory).
_LORA_2B = _lora(lr=2e-4, batch_size=8, grad_accum=2)
# 4B: 1e-4, batch 4 x 4, the recipe the memory table was derived for.
_LORA_4B = _lora(lr=1e-4, batch_size=4, grad_accum=4)
# 8B: the same rate (a rank-16 LoRA's good rate barely moves between 4B and 8B); batch 2 x 8, because
# at 8B a 24 GB card holds only a few of the longest samples even with checkpointing (the memory table).
_LORA_8B = _lora(lr=1e-4, batch_size=2, grad_accum=8)
_TINY_LOOP = LoopConfig(batch_size=4, epochs=60.0, precision="fp32", eval_records=8, log_every=10)

PRESETS: dict[str, TuneConfig] = {
    "lora-qwen3vl-2b": TuneConfig(model="qwen3-vl-2b-instruct", preset="lora-qwen3vl-2b", **_LORA_2B),
    "lora-qwen3vl-4b": TuneConfig(model="qwen3-vl-4b-instruct", preset="lora-qwen3vl-4b", **_LORA_4B),
    "lora-qwen3vl-8b": TuneConfig(model="qwen3-vl-8b-instruct", preset="lora-qwen3vl-8b", **_LORA_8B),
    "lora-robobrain25-4b": TuneConfig(model="robobrain2.5-4b", preset="lora-robobrain25-4b", **_LORA_4B),
    "lora-robobrain25-8b": TuneConfig(model="robobrain2.5-8b-nv", preset="lora-robobrain25-8b", **_LORA_8B),
    "full-tiny": TuneConfig(
        preset="full-tiny",
        adapter=AdapterConfig(method="full"),
        optim=OptimConfig(lr=2e-3, schedule="cosine", warmup_steps=5, max_grad_norm=1.0),
        loop=_TINY_LOOP,
    ),
    # From scratch: every weight trains (vision tower and merger too). The embedded default model's
    # recipe adds its pointer-attention loss so the image reaches the answer (lab/pointer_loss.py).
    "scratch-tiny": TuneConfig(
        preset="scratch-tiny",
        adapter=AdapterConfig(method="full", tune_vision=True, tune_merger=True),
        optim=OptimConfig(lr=1e-3, schedule="cosine", warmup_steps=100, weight_decay=0.01, max_grad_norm=1.0),
        loop=LoopConfig(
            batch_size=8,
            epochs=10.0,
            precision="fp32",
            eval_every=1000,
            eval_records=16,
            eval_loss_records=128,
            save_every=500,
            log_every=25,
        ),
        # not cached: the pixel values of the recipe's thousands of multi-view records outgrow memory
        data=DataConfig(cache=False),
    ),
    # LoRA on language and vision blocks of a scratch-tiny base, the merger in full; the default
    # model's adapter step runs it with the vision side frozen (and its pointer loss, from lab/).
    "lora-default": TuneConfig(
        preset="lora-default",
        adapter=AdapterConfig(
            method="lora", r=32, alpha=64.0, dropout=0.0, tune_vision=True, tune_merger=True
        ),
        optim=OptimConfig(lr=1e-3, schedule="cosine", warmup_steps=50, max_grad_norm=1.0),
        loop=LoopConfig(
            batch_size=8,
            epochs=4.0,
            precision="fp32",
            eval_every=1000,
            eval_records=16,
            eval_loss_records=128,
            save_every=500,
            log_every=25,
        ),
        data=DataConfig(cache=False),
    ),
    "lora-tiny": TuneConfig(
        preset="lora-tiny",
        adapter=AdapterConfig(method="lora", r=32, alpha=64.0, dropout=0.0),
        optim=OptimConfig(lr=3e-3, schedule="cosine", warmup_steps=5, max_grad_norm=1.0),
        loop=_TINY_LOOP,
    ),
}


def preset_names() -> tuple[str, ...]:
    return tuple(sorted(PRESETS))


def get_preset(name: str) -> TuneConfig:
    """The preset called ``name``; ``UnknownNameError`` (a ``KeyError``) listing the valid names (and
    the closest) otherwise."""
    return lookup(name, PRESETS, "tuning preset")


def resolve_config(preset: str, overrides: dict[str, Any] | None = None) -> TuneConfig:
    """``preset`` with ``overrides`` applied: keys are ``field`` or ``section.field`` (``"adapter.r"``).

    ``None`` values are skipped, so a CLI can pass every option and only those given take effect.
    """
    config = get_preset(preset)
    sections: dict[str, dict[str, Any]] = {}
    top: dict[str, Any] = {}
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        section, _, name = key.rpartition(".")
        target = sections.setdefault(section, {}) if section else top
        target[name] = value
    for section, values in sections.items():
        part = getattr(config, section, None)
        if not dataclasses.is_dataclass(part):
            raise KeyError(f"unknown config section {section!r}; sections: data, adapter, optim, loop")
        names = {f.name for f in dataclasses.fields(part)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise KeyError(f"unknown {section} field(s) {unknown}; valid: {sorted(names)}")
        top[section] = dataclasses.replace(part, **values)
    unknown = sorted(set(top) - {f.name for f in dataclasses.fields(TuneConfig)})
    if unknown:
        raise KeyError(f"unknown TuneConfig field(s) {unknown}")
    return dataclasses.replace(config, **top)

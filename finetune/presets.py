"""Named tuning presets, picked by name (a typo gets "did you mean"), then overridden field by field.

The 4B presets follow the usual LoRA recipe for Qwen-VL grounding: rank 16, alpha 32, lr 1e-4 with
cosine decay, bf16, gradient checkpointing, an effective batch of 16, vision tower frozen. The tiny
presets exist for tests: a random tiny model memorises a handful of answers with a high learning rate
(full tuning fastest; LoRA needs a high rank on such a small model). ``scratch-tiny`` trains a small
model from random weights, all of it, with pointer supervision; the embedded default's recipe runs
it (and ``lora-default``) with ``--freeze-vision`` after ``vision_pretrain --objective code``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from unilm_nav.registry import lookup

from .config import AdapterConfig, DataConfig, LoopConfig, OptimConfig, TuneConfig
from .pointer import PointerConfig

_LORA_4B = {
    "adapter": AdapterConfig(method="lora", r=16, alpha=32.0, dropout=0.05),
    "optim": OptimConfig(lr=1e-4, schedule="cosine", warmup_ratio=0.03, weight_decay=0.0),
    "loop": LoopConfig(
        batch_size=4,
        grad_accum=4,
        epochs=2.0,
        precision="bf16",
        gradient_checkpointing=True,
        eval_every=200,
        eval_records=64,
        save_every=500,
        log_every=10,
    ),
    "data": DataConfig(cache=False, num_workers=4, group_size=16),
}
_TINY_LOOP = LoopConfig(batch_size=4, epochs=60.0, precision="fp32", eval_records=8, log_every=10)

PRESETS: dict[str, TuneConfig] = {
    "lora-qwen3vl-4b": TuneConfig(model="qwen3-vl-4b-instruct", preset="lora-qwen3vl-4b", **_LORA_4B),
    "lora-robobrain25-4b": TuneConfig(model="robobrain2.5-4b", preset="lora-robobrain25-4b", **_LORA_4B),
    "full-tiny": TuneConfig(
        preset="full-tiny",
        adapter=AdapterConfig(method="full"),
        optim=OptimConfig(lr=2e-3, schedule="cosine", warmup_steps=5, max_grad_norm=1.0),
        loop=_TINY_LOOP,
    ),
    # From scratch: every weight trains (vision tower and merger too), with pointer supervision so the
    # image reaches the answer (finetune/pointer.py). The recipe of the embedded default model.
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
        pointer=PointerConfig(weight=1.0, layer=-2, head=0),
        # not cached: the pixel values of the recipe's thousands of multi-view records outgrow memory
        data=DataConfig(cache=False),
    ),
    # LoRA on language and vision blocks of a scratch-tiny base, the merger in full, pointer
    # supervision kept; the default model's adapter step runs it with the vision side frozen.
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
        pointer=PointerConfig(weight=1.0, layer=-2, head=0),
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
            raise KeyError(
                f"unknown config section {section!r}; sections: data, adapter, optim, loop, pointer"
            )
        names = {f.name for f in dataclasses.fields(part)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise KeyError(f"unknown {section} field(s) {unknown}; valid: {sorted(names)}")
        top[section] = dataclasses.replace(part, **values)
    unknown = sorted(set(top) - {f.name for f in dataclasses.fields(TuneConfig)})
    if unknown:
        raise KeyError(f"unknown TuneConfig field(s) {unknown}")
    return dataclasses.replace(config, **top)

"""Load the base model for tuning with the engine's class, and decide what trains.

The class is the one the engine serves (``Qwen3VLForConditionalGeneration``,
``Qwen2_5_VLForConditionalGeneration``), so module paths, and with them adapter keys, carry
``model.language_model`` / ``model.visual``; an adapter trained on a text-only class would not.
LoRA (peft) wraps the language model's linear layers by a full-match regex, so the vision blocks'
own ``gate_proj``/``up_proj`` (Qwen2.5-VL) stay untouched unless ``tune_vision`` is set; full tuning
freezes the vision tower and merger unless told otherwise. ``AdapterConfig.language_layers``
narrows either to some decoder layers.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .config import AdapterConfig
from .engine_view import model_class_for

MERGER_MODULES = ("merger", "deepstack_merger_list")  # Qwen3-VL also merges at intermediate vision layers
_LANGUAGE_LAYER = re.compile(r"(?:^|\.)language_model\.layers\.(\d+)\.")


@dataclass(frozen=True)
class TrainableSummary:
    """Parameter counts after ``prepare_for_tuning``; ``names`` are the trainable parameters."""

    trainable: int
    total: int
    names: tuple[str, ...]

    def describe(self) -> str:
        return f"{self.trainable:,} of {self.total:,} parameters trainable ({100 * self.trainable / self.total:.2f} %)"


def load_base_model(
    checkpoint, dtype: str = "float32", attn_implementation: str = "sdpa", allow_partial: bool = False
):
    """The checkpoint in the engine's architecture class, on CPU, in ``dtype``.

    A truncated weight file, missing tensors (which transformers would leave at random init with only
    a warning) or NaN/inf weights raise ``CheckpointError`` naming the folder (or file) and the first
    bad tensor (``checkpoints.weights_check``); ``allow_partial`` loads the last two anyway, with a warning."""
    import warnings

    import torch
    from unilm_nav.checkpoints.weights_check import (
        check_loaded_weights,
        check_weight_headers,
        own_load_report,
    )

    check_weight_headers(checkpoint.path, [f for f in checkpoint.weight_files if f.endswith(".safetensors")])
    cls = model_class_for(checkpoint.arch)
    with own_load_report():
        model, loading_info = cls.from_pretrained(
            str(checkpoint.path),
            dtype=getattr(torch, dtype),
            local_files_only=True,
            attn_implementation=attn_implementation,
            use_safetensors=True,
            output_loading_info=True,
        )
    report = check_loaded_weights(model, loading_info, checkpoint.path, allow_partial=allow_partial)
    if not report.complete:
        warnings.warn(f"--allow-partial: {report.describe()}", stacklevel=2)
    return model


def _is_vision(name: str) -> bool:
    return ".visual." in f".{name}"


def _is_merger(name: str) -> bool:
    return _is_vision(name) and any(f".{m}." in f".{name}." for m in MERGER_MODULES)


def language_layer_count(model) -> int:
    """How many decoder layers the language model has (0 for a model without one)."""
    found = {int(m.group(1)) for name, _ in model.named_parameters() if (m := _LANGUAGE_LAYER.search(name))}
    return max(found) + 1 if found else 0


def trained_language_layers(model, cfg: AdapterConfig) -> tuple[int, ...] | None:
    """``cfg.language_layers`` resolved against ``model`` (``None``: every layer trains)."""
    return cfg.resolved_layers(language_layer_count(model))


def _frozen_by_layers(name: str, layers: tuple[int, ...]) -> bool:
    """Full tuning of ``layers`` only: another decoder layer's parameter, or the token embeddings
    (which feed the frozen layers; a head tied to them is the same parameter), stays as it is."""
    found = _LANGUAGE_LAYER.search(name)
    if found:
        return int(found.group(1)) not in layers
    return "embed_tokens" in name


def merger_modules(model) -> list[str]:
    """Name suffixes of the merger modules (peft ``modules_to_save`` matches by suffix and cannot wrap a
    ``ModuleList``, so Qwen3-VL's deepstack mergers are listed one by one)."""
    import torch

    found = []
    for name, module in model.named_modules():
        if not _is_vision(name) or isinstance(module, torch.nn.ModuleList):
            continue
        parts = name.split(".")
        if parts[-1] == "merger":
            found.append("merger")
        elif len(parts) >= 2 and parts[-2] == "deepstack_merger_list":
            found.append(".".join(parts[-2:]))
    return sorted(set(found))


def prepare_for_tuning(model, cfg: AdapterConfig, gradient_checkpointing: bool = False):
    """Apply LoRA or full tuning per ``cfg``; returns the model to train (a ``PeftModel`` for LoRA)."""
    if gradient_checkpointing:
        # Non-reentrant: frozen embeddings give inputs without grad, which the reentrant variant needs.
        enable = getattr(model, "activation_checkpointing_enable", None)  # transformers >= 5.2x name
        if enable is not None:
            enable(activation_checkpointing_kwargs={"use_reentrant": False})
        else:
            model.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
        model.config.use_cache = False
    layers = trained_language_layers(model, cfg)
    if cfg.method == "lora":
        from peft import LoraConfig, get_peft_model

        lora = LoraConfig(
            r=cfg.r,
            lora_alpha=cfg.alpha,
            lora_dropout=cfg.dropout,
            target_modules=cfg.target_regex(layers),
            modules_to_save=merger_modules(model) if cfg.tune_merger else None,
            bias="none",
            task_type="CAUSAL_LM",
        )
        model = get_peft_model(model, lora)
        return _apply_freeze(model, cfg.freeze)
    for name, parameter in model.named_parameters():
        frozen = (_is_merger(name) and not cfg.tune_merger) or (
            _is_vision(name) and not _is_merger(name) and not cfg.tune_vision
        )
        if layers is not None and not _is_vision(name):
            frozen = _frozen_by_layers(name, layers)
        parameter.requires_grad_(not frozen)
    return _apply_freeze(model, cfg.freeze)


def _apply_freeze(model, pattern: str | None):
    """Freeze the trainable parameters whose name ``pattern`` matches (``AdapterConfig.freeze``)."""
    if pattern is None:
        return model
    matched = [p for name, p in model.named_parameters() if p.requires_grad and re.search(pattern, name)]
    if not matched:
        raise ValueError(f"AdapterConfig.freeze: {pattern!r} matches no trainable parameter")
    for parameter in matched:
        parameter.requires_grad_(False)
    return model


def trainable_summary(model) -> TrainableSummary:
    names, trainable, total = [], 0, 0
    seen = set()
    for name, parameter in model.named_parameters():
        if id(parameter) in seen:
            continue
        seen.add(id(parameter))
        total += parameter.numel()
        if parameter.requires_grad:
            trainable += parameter.numel()
            names.append(name)
    return TrainableSummary(trainable=trainable, total=total, names=tuple(names))


def check_language_model_targets(model) -> None:
    """LoRA layers must sit in the language model (or, deliberately, the vision tower): fail loudly."""
    from peft.tuners.lora import LoraLayer

    wrapped = [name for name, module in model.named_modules() if isinstance(module, LoraLayer)]
    if not wrapped:
        raise ValueError("LoRA matched no module: the target regex found no language-model linear layer")
    stray = [n for n in wrapped if "language_model" not in n and not _is_vision(n)]
    if stray:
        raise ValueError(f"LoRA wrapped modules outside the language model and vision tower: {stray[:3]}")

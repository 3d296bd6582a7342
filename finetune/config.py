"""Tuning configuration: frozen dataclasses, one per component, and named presets picked by name.

``TuneConfig`` holds everything a run needs; each part of the kit receives only its own sub-config
(``DataConfig`` for reading and batching, ``AdapterConfig`` for what is tuned, ``OptimConfig`` for the
optimiser and schedule, ``LoopConfig`` for steps, evaluation and checkpoints). The resolved config is
written as JSON beside every adapter and checkpoint, and ``--resume`` refuses to continue a run
whose config differs in anything that changes the result.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from dataclasses import dataclass, field
from typing import Any

from unilm_nav.data_gen.records import RECORD_STAGES

from .aux_loss import AuxiliaryLoss, RecordedAuxiliaryLoss, check_aux_losses

LORA_MODULES = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")
VISION_LORA_MODULES = ("qkv", "proj", "linear_fc1", "linear_fc2", "gate_proj", "up_proj", "down_proj")
METHODS = ("lora", "full")
PRECISIONS = ("fp32", "bf16")
LOSS_LOGITS = ("supervised", "all")
REPORT_TO = ("none", "tensorboard", "wandb")  # finetune.trackers
SCHEDULES = ("cosine", "linear", "constant")
SEED_LIMIT = 2**32  # numpy's seed range, which accelerate's set_seed also feeds


def check_number(
    owner: str,
    name: str,
    value: Any,
    *,
    integer: bool = False,
    minimum: float | None = None,
    above: float | None = None,
    below: float | None = None,
    optional: bool = False,
) -> None:
    """Refuse ``owner.name`` unless it is a (finite) number in range, with one line naming the field.

    Why here and not only on the command line: the Python API and a hand-edited ``config.json`` reach
    the loop without argparse, and a batch size of 0 there ends in a ``ZeroDivisionError`` mid-run."""
    if value is None and optional:
        return
    kind = "a whole number" if integer else "a number"
    if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
        raise ValueError(f"{owner}.{name} must be {kind}, got {value!r}")
    if not integer and not math.isfinite(value):
        raise ValueError(f"{owner}.{name} must be a finite number, got {value!r}")
    for bound, holds, words in (
        (minimum, lambda b: value >= b, "at least"),
        (above, lambda b: value > b, "above"),
        (below, lambda b: value < b, "below"),
    ):
        if bound is not None and not holds(bound):
            raise ValueError(f"{owner}.{name} must be {words} {bound:g}, got {value!r}")


@dataclass(frozen=True)
class DataConfig:
    """Where the records are and how they become batches.

    ``stage_weights`` are repeat factors per epoch (2.0: each record of that stage twice; 0.5: a
    random half; 0: left out); stages not named weigh 1. ``group_size`` batches per length group
    (longer groups waste less padding but shuffle less). ``cache`` keeps encoded samples in memory
    after their first use: right for small datasets, wrong for large images with many records.
    ``num_workers`` ``None`` picks the data workers from the CPUs (``finetune.data_workers``).
    ``val_split`` ``"none"`` evaluates nothing; a val split that is missing or empty is carved from
    the train split's scenes (``finetune.val_split``), so evaluation is never skipped silently.
    """

    train_split: str = "train"
    val_split: str = "val"
    stage_weights: tuple[tuple[str, float], ...] = ()
    max_records: int | None = None
    max_length: int = 8192
    group_size: int = 16
    cache: bool = True
    num_workers: int | None = None
    base_pose_label: str = "labelled"  # which feasible pose a base-pose record teaches (finetune.pose_labels)

    def __post_init__(self) -> None:
        from .pose_labels import POSE_LABELS

        if self.base_pose_label not in POSE_LABELS:
            raise ValueError(
                f"DataConfig.base_pose_label must be one of {POSE_LABELS}, got {self.base_pose_label!r}"
            )
        check_number("DataConfig", "max_records", self.max_records, integer=True, minimum=1, optional=True)
        check_number("DataConfig", "max_length", self.max_length, integer=True, minimum=1)
        check_number("DataConfig", "group_size", self.group_size, integer=True, minimum=1)
        check_number("DataConfig", "num_workers", self.num_workers, integer=True, minimum=0, optional=True)

    def weights(self) -> dict[str, float]:
        weights = {stage: 1.0 for stage in RECORD_STAGES}
        for stage, weight in self.stage_weights:
            if stage not in weights:
                raise ValueError(
                    f"DataConfig.stage_weights: unknown stage {stage!r}; stages: {RECORD_STAGES}"
                )
            if weight < 0:
                raise ValueError(f"DataConfig.stage_weights: {stage} weight must be >= 0, got {weight}")
            weights[stage] = float(weight)
        return weights


@dataclass(frozen=True)
class AdapterConfig:
    r"""What is tuned. LoRA targets only the language model's linear layers unless told otherwise.

    ``tune_vision`` adds the vision blocks (LoRA) or unfreezes them (full); ``tune_merger`` trains
    the vision-to-language merger in full (saved inside the adapter as peft ``modules_to_save``).
    ``language_layers`` (``None``: all) names the only text decoder layers that train (negative
    counts from the last): LoRA wraps only their linears; full tuning also freezes the token
    embeddings (and a head tied to them), while the final norm and an untied head still train.
    Why: a lesson taught to the top layers cannot move what the layers under them compute, so a
    skill read from a lower layer (the embedded model's pointer head, ``lab/pointer_loss.py``) survives it exactly.
    ``freeze`` (a regular expression, searched in each parameter's name) keeps the parameters it
    matches as they are on top of all that; one that matches no trainable parameter is refused.
    With both, a layer's attention weights can be kept while its values and MLP still train
    (``--language-layers 2,3 --freeze 'layers\.2\.(input_layernorm|self_attn\.(q|k)_)'``).
    """

    method: str = "lora"
    r: int = 16
    alpha: float = 32.0
    dropout: float = 0.05
    modules: tuple[str, ...] = LORA_MODULES
    tune_vision: bool = False
    tune_merger: bool = False
    language_layers: tuple[int, ...] | None = None
    freeze: str | None = None

    def __post_init__(self) -> None:
        if self.freeze is not None:
            try:
                re.compile(self.freeze)
            except re.error as error:
                raise ValueError(
                    f"AdapterConfig.freeze: {self.freeze!r} is not a regular expression ({error})"
                ) from None
        if self.method not in METHODS:
            raise ValueError(f"AdapterConfig.method must be one of {METHODS}, got {self.method!r}")
        check_number("AdapterConfig", "r", self.r, integer=True, minimum=1)
        check_number("AdapterConfig", "alpha", self.alpha, above=0)
        check_number("AdapterConfig", "dropout", self.dropout, minimum=0, below=1)
        if self.language_layers is not None:
            if not self.language_layers:
                raise ValueError("AdapterConfig.language_layers is empty; leave it None to train every layer")
            if any(isinstance(i, bool) or not isinstance(i, int) for i in self.language_layers):
                raise ValueError(
                    f"AdapterConfig.language_layers must be integers, got {self.language_layers!r}"
                )

    def resolved_layers(self, count: int) -> tuple[int, ...] | None:
        """``language_layers`` as sorted indices in ``range(count)`` (``None``: every layer trains)."""
        if self.language_layers is None:
            return None
        for index in self.language_layers:
            if not -count <= index < count:
                raise ValueError(
                    f"AdapterConfig.language_layers: layer {index} does not exist in a language model "
                    f"of {count} layers"
                )
        return tuple(sorted({index % count for index in self.language_layers}))

    def target_regex(self, layers: tuple[int, ...] | None = None) -> str:
        """peft ``target_modules`` (full match): the language model's linears (only those of the
        decoder ``layers`` when given, resolved indices), and the vision blocks'."""
        where = rf"layers\.({'|'.join(map(str, layers))})\." if layers is not None else ""
        language = rf".*\.language_model\.{where}.*\.({'|'.join(self.modules)})"
        if not self.tune_vision:
            return language
        return rf"{language}|.*\.visual\.blocks\.\d+\..*\.({'|'.join(VISION_LORA_MODULES)})"


@dataclass(frozen=True)
class OptimConfig:
    """AdamW and its schedule; ``warmup_steps`` wins over ``warmup_ratio`` when set."""

    lr: float = 2e-4
    weight_decay: float = 0.0
    betas: tuple[float, float] = (0.9, 0.999)
    schedule: str = "cosine"
    warmup_ratio: float = 0.03
    warmup_steps: int | None = None
    max_grad_norm: float = 1.0

    def __post_init__(self) -> None:
        if self.schedule not in SCHEDULES:
            raise ValueError(f"OptimConfig.schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        check_number("OptimConfig", "lr", self.lr, above=0)
        check_number("OptimConfig", "weight_decay", self.weight_decay, minimum=0)
        if not isinstance(self.betas, (tuple, list)) or len(self.betas) != 2:
            raise ValueError(f"OptimConfig.betas must be two numbers, got {self.betas!r}")
        for beta in self.betas:
            check_number("OptimConfig", "betas", beta, minimum=0, below=1)
        check_number("OptimConfig", "warmup_ratio", self.warmup_ratio, minimum=0, below=1)
        check_number("OptimConfig", "warmup_steps", self.warmup_steps, integer=True, minimum=0, optional=True)
        check_number("OptimConfig", "max_grad_norm", self.max_grad_norm, minimum=0)  # 0: no clipping

    def warmup(self, total_steps: int) -> int:
        return self.warmup_steps if self.warmup_steps is not None else round(self.warmup_ratio * total_steps)


@dataclass(frozen=True)
class LoopConfig:
    """Steps, precision, evaluation and checkpoints.

    ``max_steps`` (optimizer steps) wins over ``epochs``. ``stop_after_steps`` ends the run early
    with a checkpoint while keeping the schedule of the full run: a planned preemption, continued by
    ``resume``. ``eval_every``/``save_every`` of 0 mean "at the end only". ``eval_records`` val
    records are answered by generation; the eval loss uses the first ``eval_loss_records`` (all when
    ``None``). ``point_tolerance_px`` is the radius within which a predicted affordance pixel counts
    as a hit. ``loss_logits`` is where the LM head runs for the loss: ``"supervised"``, only at the
    positions whose next token has a label (``finetune.supervised_loss``), or ``"all"``, transformers'
    own ``labels=`` loss over every position: the same loss, the reference, at a memory cost that grows
    with prompt length times vocabulary. ``memory_budget_gb`` is the memory the run may use before it
    refuses to start (``finetune.memory_estimate``): ``None`` what the device reports free, 0 no check.
    ``report_to`` also sends the logged metrics to TensorBoard or Weights & Biases (``finetune.trackers``).
    """

    batch_size: int = 4
    grad_accum: int = 1
    epochs: float = 1.0
    max_steps: int | None = None
    stop_after_steps: int | None = None
    precision: str = "bf16"
    gradient_checkpointing: bool = False
    seed: int = 0
    device: str = "auto"
    eval_every: int = 0
    eval_records: int = 32
    eval_loss_records: int | None = None
    eval_max_new_tokens: int = 64
    point_tolerance_px: float = 10.0
    pose_tolerance_m: float = 0.10
    save_every: int = 0
    keep_checkpoints: int = 2
    log_every: int = 10
    progress: bool = True
    loss_logits: str = "supervised"
    memory_budget_gb: float | None = None
    report_to: str = "none"

    def __post_init__(self) -> None:
        if self.report_to not in REPORT_TO:
            raise ValueError(f"LoopConfig.report_to must be one of {REPORT_TO}, got {self.report_to!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"LoopConfig.precision must be one of {PRECISIONS}, got {self.precision!r}")
        if self.loss_logits not in LOSS_LOGITS:
            raise ValueError(f"LoopConfig.loss_logits must be one of {LOSS_LOGITS}, got {self.loss_logits!r}")
        check_number(
            "LoopConfig", "memory_budget_gb", self.memory_budget_gb, minimum=0, optional=True
        )  # 0: no check
        for name in ("batch_size", "grad_accum", "eval_max_new_tokens", "keep_checkpoints", "log_every"):
            check_number("LoopConfig", name, getattr(self, name), integer=True, minimum=1)
        for name in ("max_steps", "stop_after_steps", "eval_loss_records"):  # None: unset
            check_number("LoopConfig", name, getattr(self, name), integer=True, minimum=1, optional=True)
        for name in ("eval_every", "save_every", "eval_records"):  # every/save 0: at the end only
            check_number("LoopConfig", name, getattr(self, name), integer=True, minimum=0)
        check_number("LoopConfig", "epochs", self.epochs, above=0)
        check_number("LoopConfig", "seed", self.seed, integer=True, minimum=0, below=SEED_LIMIT)
        check_number("LoopConfig", "point_tolerance_px", self.point_tolerance_px, minimum=0)
        check_number("LoopConfig", "pose_tolerance_m", self.pose_tolerance_m, minimum=0)


# Fields that may change between a run and its ``--resume`` without changing what is computed.
RESUMABLE_FIELDS = {
    "resume",
    "loop.stop_after_steps",
    "loop.eval_every",
    "loop.save_every",
    "loop.log_every",
    "loop.progress",
    "loop.keep_checkpoints",
    "loop.eval_records",
    "loop.eval_loss_records",
    "data.num_workers",
    "data.cache",
    "loop.loss_logits",
    "loop.memory_budget_gb",
    "loop.report_to",
    "allow_partial",
}


@dataclass(frozen=True)
class TuneConfig:
    """One tuning run: base model, records, output folder and the component configs. ``aux_losses``:
    auxiliary losses added to the answer's (``finetune.aux_loss``; set by code, never by a flag or a
    file). ``allow_partial`` loads a base checkpoint with missing or non-finite tensors anyway
    (``checkpoints.weights_check``)."""

    model: str = ""
    data_dir: str = ""
    out: str = ""
    preset: str = ""
    resume: bool = False
    allow_partial: bool = False
    data: DataConfig = field(default_factory=DataConfig)
    adapter: AdapterConfig = field(default_factory=AdapterConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    aux_losses: tuple[AuxiliaryLoss, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "aux_losses", check_aux_losses(self.aux_losses))

    def to_dict(self) -> dict[str, Any]:
        values = dataclasses.asdict(dataclasses.replace(self, aux_losses=()))
        values["aux_losses"] = [loss.to_dict() for loss in self.aux_losses]
        return values

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TuneConfig:
        """A recorded config (``to_dict``'s output) read back; its ``aux_losses`` come back as
        ``RecordedAuxiliaryLoss`` records. A record from before the plug-in (a ``pointer`` section)
        reads as the pointer loss's record when its weight was above 0 (``lab/pointer_loss.py``
        writes the same fields), and as no loss otherwise."""
        parts = {"data": DataConfig, "adapter": AdapterConfig, "optim": OptimConfig, "loop": LoopConfig}
        values = dict(values)
        legacy = values.pop("pointer", None)
        recorded = [dict(r) for r in values.pop("aux_losses", None) or ()]
        if isinstance(legacy, dict) and float(legacy.get("weight", 0.0) or 0.0) > 0:
            recorded.append({"name": "pointer", **legacy})
        kwargs = {k: v for k, v in values.items() if k not in parts}
        kwargs["aux_losses"] = tuple(RecordedAuxiliaryLoss(record) for record in recorded)
        for name, part in parts.items():
            raw = dict(values.get(name, {}))
            for f in dataclasses.fields(part):
                if f.name in raw and isinstance(raw[f.name], list):
                    raw[f.name] = tuple(tuple(x) if isinstance(x, list) else x for x in raw[f.name])
            kwargs[name] = part(**raw)
        return cls(**kwargs)


def config_differences(old: TuneConfig, new: TuneConfig) -> list[str]:
    """``section.field: old -> new`` for every field that differs and matters to the result."""

    def flat(config: TuneConfig) -> dict[str, Any]:
        out = {}
        for key, value in json.loads(config.to_json()).items():
            if isinstance(value, dict):
                out.update({f"{key}.{k}": v for k, v in value.items()})
            else:
                out[key] = value
        return out

    a, b = flat(old), flat(new)
    return [
        f"{k}: {a.get(k)!r} -> {b.get(k)!r}"
        for k in sorted(set(a) | set(b))
        if a.get(k) != b.get(k) and k not in RESUMABLE_FIELDS
    ]

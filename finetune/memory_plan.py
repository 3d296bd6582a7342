"""A run's memory plan: its tokens per sample, the estimated peak for its batch, and the refusal.

Glue between ``train.run`` and ``memory_estimate``: reads what the run will train on (sample lengths
from ``run_data``, answers tokenized, the checkpoint's ``config.json``), estimates the peak of its
worst batch (the longest samples together: length grouping puts them there) and compares it with the
memory the device reports, before the model is loaded. Kept apart so ``--dry-run``, the benchmark and
the tests call the same code the run does.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from .memory_estimate import (
    GB,
    MemoryBudgetError,
    MemoryEstimate,
    StageTokens,
    answer_tokens,
    available_bytes,
    estimate_peak,
    gb,
    largest_fitting_batch,
    resident_bytes,
    stage_tokens,
    summary_lines,
    text_section,
)


@dataclass(frozen=True)
class MemoryPlan:
    """What a run prints first: ``stages`` (tokens per sample), ``estimate`` for the chosen batch, and
    ``budget`` (bytes; ``None`` when the check is off) with where that figure came from."""

    stages: list[StageTokens]
    estimate: MemoryEstimate
    budget: float | None
    budget_source: str

    def lines(self) -> list[str]:
        return summary_lines(self.stages, self.estimate, self.budget, self.budget_source)

    @property
    def fits(self) -> bool:
        return self.budget is None or self.estimate.total <= self.budget


def plan_memory(cfg, checkpoint, data, view, device, processes_per_device: int = 1) -> MemoryPlan:
    """The plan of ``cfg`` (a ``TuneConfig``) on ``data`` (``RunData``) for ``checkpoint``, whose images
    ``view`` (the run's ``EngineView``) resizes as the engine does.

    ``processes_per_device``: processes that share this device's memory (CPU processes of one machine).
    """
    from .engine_view import model_class_for

    config_dict = json.loads((checkpoint.path / "config.json").read_text())
    arch_class = model_class_for(checkpoint.arch)
    plan = data.plan
    supervised = answer_tokens(data.train["answer"], view.tokenizer)
    stages = stage_tokens(plan.stages, plan.lengths, supervised)
    longest = int(max(range(len(plan.lengths)), key=lambda i: plan.lengths[i]))
    tokens = int(plan.lengths[longest])
    layers = int(text_section(config_dict)["num_hidden_layers"])
    pixels = view.budget  # the engine's pixel budget

    def estimate_for(
        batch_size: int, gradient_checkpointing: bool = cfg.loop.gradient_checkpointing
    ) -> MemoryEstimate:
        return estimate_peak(
            config_dict,
            arch_class,
            cfg.adapter,
            batch_size=batch_size,
            tokens=tokens,
            supervised_tokens=max(supervised),
            image_patches=image_patches(data.train, longest, checkpoint.arch, pixels),
            precision=cfg.loop.precision,
            gradient_checkpointing=gradient_checkpointing,
            attention="eager" if any(aux.needs_attentions for aux in cfg.aux_losses) else "sdpa",
            loss_logits=cfg.loop.loss_logits,
            runtime_bytes=_runtime_bytes(device),
            trained_layers=cfg.adapter.resolved_layers(layers),
            foreach_step=_is_cuda(device),
        )

    estimate = estimate_for(cfg.loop.batch_size)
    budget, source = _budget(cfg.loop.memory_budget_gb, device, processes_per_device)
    result = MemoryPlan(stages=stages, estimate=estimate, budget=budget, budget_source=source)
    if not result.fits:
        raise MemoryBudgetError(_refusal(cfg, estimate, budget, source, estimate_for))
    return result


def image_patches(dataset, index: int, arch: str, budget) -> tuple[int, ...]:
    """Vision patches (before merging) of each image of record ``index``, resized as the engine resizes."""
    from unilm_nav.engine.images import ARCH_PATCH_SIZE, resized_size

    from .run_data import _raw_rows
    from .samples import image_size_from_bytes

    patch = ARCH_PATCH_SIZE[arch]
    out = []
    for image in _raw_rows(dataset.select([index]))[0]["images"]:
        size = resized_size(*image_size_from_bytes(image), arch, budget)
        out.append((size.width // patch) * (size.height // patch))
    return tuple(out)


def _is_cuda(device) -> bool:
    return getattr(device, "type", str(device)) == "cuda"


def _runtime_bytes(device) -> float:
    """CPU: what this process holds now (torch, the tokenizer, the records); CUDA: nothing, since
    ``mem_get_info``'s free figure already excludes the context."""
    return 0.0 if _is_cuda(device) else resident_bytes()


def _budget(memory_budget_gb: float | None, device, processes_per_device: int) -> tuple[float | None, str]:
    if memory_budget_gb == 0:
        return None, "(check off: --memory-budget-gb 0)"
    if memory_budget_gb is not None:
        return memory_budget_gb * GB, "(--memory-budget-gb)"
    free, where = available_bytes(device)
    if processes_per_device > 1:
        return free / processes_per_device, f"{where}, shared by {processes_per_device} processes"
    return free, where


def _refusal(cfg, estimate: MemoryEstimate, budget: float, source: str, estimate_for) -> str:
    """One line: what does not fit, and the flags that would."""
    fitting = largest_fitting_batch(estimate_for, budget, cfg.loop.batch_size - 1)
    options = []
    if fitting:
        accum = -(-cfg.loop.batch_size * cfg.loop.grad_accum // fitting)
        options.append(f"--batch-size {fitting} (with --grad-accum {accum} for the same effective batch)")
    if not cfg.loop.gradient_checkpointing and estimate_for(cfg.loop.batch_size, True).total <= budget:
        options.append("--gradient-checkpointing")
    if cfg.loop.loss_logits == "all":
        options.append("--loss-logits supervised")
    advice = "; try " + " or ".join(options) if options else "; no smaller batch fits: use a larger device"
    return (
        f"--batch-size {cfg.loop.batch_size} needs an estimated {gb(estimate.total)} "
        f"({', '.join(f'{k} {gb(v)}' for k, v in estimate.parts.items())}), more than the {gb(budget)} "
        f"{source}{advice} (--memory-budget-gb 0 skips this check)"
    )

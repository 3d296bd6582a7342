"""``OUT/summary.json``: how a run went, in one small file a script or a person reads first.

Why: a run's own log (``metrics.jsonl``) is one line per log step and evaluation, and its last train
loss is one noisy batch (the issue's "last loss 3.305" on a curve zigzagging 0.8-4.4); what a user
asks is how long it took, how fast it went, where the loss settled and the best val loss. Every
figure here is computed from the same values the loop logs, so the two always agree:

- the train loss smoothed as TensorBoard smooths it: an exponential moving average, debiased so the
  first steps are not pulled towards 0, over about ``SMOOTHING_SHARE`` of the run's planned steps
  (``smoothing_weight``: at least 3 steps, at most 100). Why not one weight for every run: TensorBoard's
  fixed weight lags a 10-step run by the whole run and barely smooths a 10,000-step one;
- samples per second of *this* session's training loop (evaluations included; a resumed run counts
  from its restart, as ``metrics.jsonl``'s ``samples_per_s`` does), wall time from start to export.

Written atomically (a temporary file renamed), so a reader never sees half a file.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

SMOOTHING_SHARE = 0.05  # of the planned steps: the EMA's window
SMOOTHING_WINDOW = (3, 100)  # steps, the window's bounds
SUMMARY_FILE = "summary.json"


def smoothing_weight(total_steps: int) -> float:
    """The EMA weight per step for a run of ``total_steps``: ``1 - 1 / window`` (module docstring)."""
    low, high = SMOOTHING_WINDOW
    window = min(high, max(low, SMOOTHING_SHARE * total_steps))
    return 1.0 - 1.0 / window


def ema(values: Sequence[float], weight: float) -> list[float]:
    """The debiased exponential moving average of ``values`` (TensorBoard's scalar smoothing)."""
    smoothed, average = [], 0.0
    for count, value in enumerate(values, start=1):
        average = weight * average + (1 - weight) * value
        smoothed.append(average / (1 - weight**count))
    return smoothed


@dataclass(frozen=True)
class RunSummary:
    """What ``summary.json`` holds; losses are per supervised answer token, times in seconds."""

    model: str
    base_checkpoint: str
    preset: str
    steps: int
    total_steps: int
    finished: bool
    samples: int
    session_samples: int
    samples_per_s: float | None
    wall_time_s: float
    train_loop_s: float
    final_train_loss: float | None
    final_train_loss_smoothed: float | None
    smoothing: str
    final_eval_loss: float | None
    final_eval_step: int | None
    best_eval_loss: float | None
    best_eval_step: int | None
    evaluations: int
    val: str
    export_dir: str | None
    resumed: bool

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2) + "\n"


def summarise(
    cfg,
    progress,
    *,
    base_checkpoint: str,
    total_steps: int,
    session_samples: int,
    train_loop_s: float,
    wall_time_s: float,
    val: str,
    export_dir: str | None,
) -> RunSummary:
    """The summary of a run from its config and ``TrainingProgress`` (losses and evals of every session)."""
    raw = [loss for _, loss, _ in progress.losses]
    weight = smoothing_weight(total_steps)
    smoothed = ema(raw, weight)
    evals = [
        (step, metrics["eval_loss"])
        for step, metrics in progress.evals
        if isinstance(metrics.get("eval_loss"), float) and math.isfinite(metrics["eval_loss"])
    ]
    best = min(evals, key=lambda pair: pair[1]) if evals else (None, None)
    final = evals[-1] if evals else (None, None)
    return RunSummary(
        model=cfg.model,
        base_checkpoint=base_checkpoint,
        preset=cfg.preset,
        steps=progress.step,
        total_steps=total_steps,
        finished=progress.step >= total_steps,
        samples=progress.samples_seen,
        session_samples=session_samples,
        samples_per_s=session_samples / train_loop_s if train_loop_s > 0 else None,
        wall_time_s=wall_time_s,
        train_loop_s=train_loop_s,
        final_train_loss=raw[-1] if raw else None,
        final_train_loss_smoothed=smoothed[-1] if smoothed else None,
        smoothing=f"EMA, weight {weight:.3g} per step (about {1 / (1 - weight):.0f} steps), debiased",
        final_eval_loss=final[1],
        final_eval_step=final[0],
        best_eval_loss=best[1],
        best_eval_step=best[0],
        evaluations=len(evals),
        val=val,
        export_dir=export_dir,
        resumed=bool(cfg.resume),
    )


def write_summary(folder: str | Path, summary: RunSummary) -> Path:
    """``folder/summary.json``, replaced atomically."""
    path = Path(folder) / SUMMARY_FILE
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(summary.to_json())
    os.replace(tmp, path)
    return path


def summary_line(summary: RunSummary) -> str:
    """The last line ``tune`` prints: steps, time, speed, the smoothed loss and the val loss."""
    parts = [f"step {summary.steps}/{summary.total_steps} in {_duration(summary.wall_time_s)}"]
    if summary.samples_per_s is not None:
        parts.append(f"{summary.samples_per_s:.2f} samples/s")
    if summary.final_train_loss_smoothed is not None:
        parts.append(
            f"train loss {summary.final_train_loss_smoothed:.4f} (smoothed; last step {summary.final_train_loss:.4f})"
        )
    if summary.best_eval_loss is not None:
        parts.append(
            f"val loss {summary.final_eval_loss:.4f} (best {summary.best_eval_loss:.4f} at step {summary.best_eval_step})"
        )
    else:
        parts.append(f"no val loss ({summary.val})")
    return ", ".join(parts)


def _duration(seconds: float) -> str:
    minutes, rest = divmod(int(round(seconds)), 60)
    return f"{minutes} min {rest} s" if minutes else f"{seconds:.1f} s"

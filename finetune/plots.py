"""The loss curve of a run as a PNG (matplotlib's Agg backend: no display needed on a cluster)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

LOG_SCALE_ABOVE = 4.0  # max / min loss beyond which the loss axis is logarithmic


def write_loss_curve(
    losses: Sequence, evals: Sequence, path: str | Path, title: str = "", total_steps: int | None = None
) -> Path:
    """Train loss per optimizer step, raw and faint behind its smoothed curve (``run_summary.ema`` with
    the weight for ``total_steps``, default the steps logged: the curve ``summary.json`` reports),
    val loss at each evaluation, and val answer accuracy.

    Why both train curves: one step's loss is one small batch, so the raw curve of a short run
    zigzags by a factor of several; the smoothed one shows the trend, the raw one how noisy it is."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .run_summary import ema, smoothing_weight

    figure, axis = plt.subplots(figsize=(7, 4), dpi=110)
    if losses:
        steps, values = [s for s, _, _ in losses], [v for _, v, _ in losses]
        axis.plot(steps, values, color="tab:blue", alpha=0.25, linewidth=0.8, label="train loss (per step)")
        weight = smoothing_weight(total_steps or len(values))
        axis.plot(
            steps,
            ema(values, weight),
            color="tab:blue",
            linewidth=2.2,
            label=f"train loss (EMA over ~{1 / (1 - weight):.0f} steps)",
        )
    evaluated = [(s, m["eval_loss"]) for s, m in evals if m.get("eval_loss") is not None]
    if evaluated:
        axis.plot(*zip(*evaluated), "o-", color="tab:orange", markersize=6, linewidth=1.2, label="val loss")
    axis.set_xlabel("optimizer step")
    axis.set_ylabel("loss (answer tokens)")
    positive = [v for _, v, _ in losses] + [v for _, v in evaluated]
    if positive and min(positive) > 0 and max(positive) / min(positive) > LOG_SCALE_ABOVE:
        from matplotlib.ticker import FuncFormatter

        axis.set_yscale("log")
        axis.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    axis.grid(True, which="major", alpha=0.3)
    handles, labels = axis.get_legend_handles_labels()
    accuracy = [(s, m["answer_accuracy"]) for s, m in evals if m.get("answer_accuracy") is not None]
    if accuracy:
        right = axis.twinx()
        right.plot(*zip(*accuracy), "s--", color="tab:green", label="val answer accuracy")
        right.set_ylim(-0.02, 1.02)
        right.set_ylabel("answer accuracy")
        more = right.get_legend_handles_labels()
        handles, labels = handles + more[0], labels + more[1]
    if handles:  # below the axes: a legend inside would cover the first steps' curve
        figure.legend(handles, labels, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    axis.set_title(title or "tuning loss")
    figure.tight_layout(rect=(0, 0.06 if handles else 0, 1, 1))
    path = Path(path)
    figure.savefig(path)
    plt.close(figure)
    return path

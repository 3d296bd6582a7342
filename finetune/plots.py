"""The loss curve of a run as a PNG (matplotlib's Agg backend: no display needed on a cluster)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path


def write_loss_curve(losses: Sequence, evals: Sequence, path: str | Path, title: str = "") -> Path:
    """Train loss per optimizer step, eval loss (and answer accuracy) at each evaluation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(7, 4), dpi=110)
    if losses:
        steps, values = [s for s, _, _ in losses], [v for _, v, _ in losses]
        axis.plot(steps, values, label="train loss", linewidth=1.2)
    evaluated = [(s, m["eval_loss"]) for s, m in evals if m.get("eval_loss") is not None]
    if evaluated:
        axis.plot(*zip(*evaluated), "o-", label="val loss")
    axis.set_xlabel("optimizer step")
    axis.set_ylabel("loss (answer tokens)")
    axis.set_yscale("log" if losses and min(v for _, v, _ in losses) > 0 else "linear")
    accuracy = [(s, m["answer_accuracy"]) for s, m in evals if m.get("answer_accuracy") is not None]
    if accuracy:
        right = axis.twinx()
        right.plot(*zip(*accuracy), "s--", color="tab:green", label="val answer accuracy")
        right.set_ylim(-0.02, 1.02)
        right.set_ylabel("answer accuracy")
        right.legend(loc="upper right")
    axis.legend(loc="upper left" if accuracy else "best")
    axis.set_title(title or "tuning loss")
    figure.tight_layout()
    path = Path(path)
    figure.savefig(path)
    plt.close(figure)
    return path

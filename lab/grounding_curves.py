"""Grounding curves of tuning runs: the pointer head's accuracy and the val loss with real and with
shuffled images, as one PNG (matplotlib's Agg backend). Moved here from the tuning kit's plots with
the pointer loss (``lab/pointer_loss.py``), whose metric it draws."""

from __future__ import annotations

from pathlib import Path


def write_grounding_curves(runs: dict[str, str | Path], path: str | Path) -> Path:
    """Did the image reach the answer? Per run (name -> ``metrics.jsonl``): the pointer head's accuracy
    (``pointer_accuracy``, logged every ``log_every`` steps by ``lab.pointer_loss``) and, at each
    evaluation, the val loss with real and with shuffled images: equal losses mean the model ignores its images."""
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8), dpi=110)
    offset = 0
    for name, metrics in runs.items():
        lines = [json.loads(line) for line in Path(metrics).read_text().splitlines() if line.strip()]
        logged = [(offset + m["step"], m["pointer_accuracy"]) for m in lines if "pointer_accuracy" in m]
        if logged:
            left.plot(*zip(*logged), label=name, linewidth=1.2)
        evals = [m for m in lines if m.get("eval_loss") is not None]
        if evals:
            right.plot(
                [offset + m["step"] for m in evals],
                [m["eval_loss"] for m in evals],
                "o-",
                label=f"{name}: val loss",
            )
            shuffled = [
                (offset + m["step"], m["eval_loss_shuffled_images"])
                for m in evals
                if m.get("eval_loss_shuffled_images") is not None
            ]
            if shuffled:
                right.plot(*zip(*shuffled), "x--", label=f"{name}: images shuffled")
        offset = max([offset] + [offset + m["step"] for m in lines if "step" in m])
    left.set_xlabel("optimizer step (runs in sequence)")
    left.set_ylabel("pointer head accuracy")
    left.set_ylim(0, 1)
    left.legend(loc="best")
    right.set_xlabel("optimizer step (runs in sequence)")
    right.set_ylabel("val loss (answer tokens)")
    right.legend(loc="best", fontsize=8)
    figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    plt.close(figure)
    return path


def main(argv: list[str] | None = None) -> int:
    """``python -m lab.grounding_curves --out PNG NAME=RUN_DIR ...``: the grounding curves."""
    import argparse

    parser = argparse.ArgumentParser(description=write_grounding_curves.__doc__)
    parser.add_argument("runs", nargs="+", help="NAME=RUN_DIR (each with metrics.jsonl), in training order")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    runs = dict(item.split("=", 1) for item in args.runs)
    print(write_grounding_curves({k: Path(v) / "metrics.jsonl" for k, v in runs.items()}, args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Reports: the paper-layout Markdown table and PNG plots, for one run or several side by side."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping


def _pct(value) -> str:
    return "–" if value is None else f"{100 * value:.1f}"


COLUMNS = (
    ("FindObj", ("chained", "find_obj")),
    ("Pick", ("chained", "pick")),
    ("FindRec", ("chained", "find_rec")),
    ("Overall", ("chained", "overall")),
    ("Average", ("chained", "average")),
    ("Pick SR", ("success_rates", "pick")),
    ("Place SR", ("success_rates", "place")),
    ("Rel. place SR", ("success_rates", "place_relational")),
    ("View acc.", ("diagnostics", "view_accuracy")),
    ("Aff. hit", ("diagnostics", "affordance_hit_rate")),
    ("Pose feas.", ("diagnostics", "pose_feasibility")),
)


def markdown_table(runs: Mapping[str, dict]) -> str:
    """One row per method (``runs`` maps a method name to its metrics.json), success rates in %."""
    header = "| Method | " + " | ".join(name for name, _ in COLUMNS) + " | Episodes |"
    rule = "|" + "---|" * (len(COLUMNS) + 2)
    rows = []
    for method, metrics in runs.items():
        cells = [_pct(metrics.get(group, {}).get(key)) for _, (group, key) in COLUMNS]
        rows.append(f"| {method} | " + " | ".join(cells) + f" | {metrics.get('episodes', 0)} |")
    return "\n".join([header, rule, *rows]) + "\n"


def failure_table(runs: Mapping[str, dict]) -> str:
    stages = ("navigation", "view_selection", "affordance", "base_pose", "manipulation")
    header = "| Method | " + " | ".join(stages) + " |"
    rule = "|" + "---|" * (len(stages) + 1)
    rows = [f"| {m} | " + " | ".join(str(r.get("failure_breakdown", {}).get(s, 0)) for s in stages) + " |"
            for m, r in runs.items()]
    return "\n".join([header, rule, *rows]) + "\n"


def plot_stage_rates(runs: Mapping[str, dict], path: str | Path) -> Path:
    """Grouped bar chart: the chained stage SRs (or single-task SRs) per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = ["Pick SR", "Place SR", "FindObj", "Pick", "FindRec", "Overall", "View acc.", "Aff. hit", "Pose feas."]
    lookup = dict(COLUMNS)
    methods = list(runs)
    width = 0.8 / max(1, len(methods))
    fig, ax = plt.subplots(figsize=(max(7, 1.2 * len(names)), 4))
    for i, method in enumerate(methods):
        values = []
        for name in names:
            group, key = lookup[name]
            value = runs[method].get(group, {}).get(key)
            values.append(np.nan if value is None else 100 * value)
        ax.bar(np.arange(len(names)) + i * width, values, width, label=method)
    ax.set_xticks(np.arange(len(names)) + width * (len(methods) - 1) / 2, names, rotation=20)
    ax.set_ylabel("%")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_failure_breakdown(runs: Mapping[str, dict], path: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stages = ("navigation", "view_selection", "affordance", "base_pose", "manipulation")
    fig, ax = plt.subplots(figsize=(7, 3.5))
    bottoms = [0] * len(runs)
    for stage in stages:
        counts = [runs[m].get("failure_breakdown", {}).get(stage, 0) for m in runs]
        ax.bar(list(runs), counts, bottom=bottoms, label=stage)
        bottoms = [b + c for b, c in zip(bottoms, counts)]
    ax.set_ylabel("failed episodes (first failing stage)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path

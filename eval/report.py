"""Reports: the paper-layout Markdown table and PNG plots, for one run or several side by side.

Each success rate is shown with its count and 95 % Wilson interval, e.g. ``12.5 (5/40, 5.5–26.1)``, read
from ``metrics.json``'s ``intervals`` (``metrics.rate_intervals``); a metrics file written before
intervals existed shows the bare rate. ``eval compare``'s checks and paired tests are in ``compare.py``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path


def _pct(value) -> str:
    return "–" if value is None else f"{100 * value:.1f}"


def rate_cell(metrics: dict, group: str, key: str) -> str:
    """``rate (k/n, low–high)`` in %, or the bare rate when the run has no count for it."""
    value = metrics.get(group, {}).get(key)
    count = metrics.get("intervals", {}).get(group, {}).get(key)
    if value is None or not count or count.get("low") is None:
        return _pct(value)
    return f"{_pct(value)} ({count['successes']}/{count['n']}, {_pct(count['low'])}–{_pct(count['high'])})"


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
    """One row per method (``runs`` maps a method name to its metrics.json), success rates in % with
    their count and 95 % Wilson interval."""
    header = "| Method | " + " | ".join(name for name, _ in COLUMNS) + " | Episodes |"
    rule = "|" + "---|" * (len(COLUMNS) + 2)
    rows = []
    for method, metrics in runs.items():
        cells = [rate_cell(metrics, group, key) for _, (group, key) in COLUMNS]
        rows.append(f"| {method} | " + " | ".join(cells) + f" | {metrics.get('episodes', 0)} |")
    return "\n".join([header, rule, *rows]) + "\n"


FAILURE_STAGES = ("navigation", "view_selection", "affordance", "base_pose", "manipulation")


def failure_shares(metrics: dict) -> dict[str, tuple[int, float | None]]:
    """Per stage: ``(failed episodes whose first wrong stage it is, their share of the run's episodes)``.
    Shares make runs of different sizes comparable; the counts say how much each share rests on."""
    episodes = metrics.get("episodes") or 0
    breakdown = metrics.get("failure_breakdown", {})
    return {
        stage: (breakdown.get(stage, 0), breakdown.get(stage, 0) / episodes if episodes else None)
        for stage in FAILURE_STAGES
    }


def failure_table(runs: Mapping[str, dict]) -> str:
    """Failed episodes by first wrong stage, each cell ``count (% of the run's episodes)``."""
    header = "| Method | " + " | ".join(FAILURE_STAGES) + " | Episodes |"
    rule = "|" + "---|" * (len(FAILURE_STAGES) + 2)
    rows = []
    for method, metrics in runs.items():
        shares = failure_shares(metrics)
        cells = [
            f"{count} ({_pct(share)} %)" if share is not None else str(count)
            for count, share in shares.values()
        ]
        rows.append(f"| {method} | " + " | ".join(cells) + f" | {metrics.get('episodes', 0)} |")
    return "\n".join([header, rule, *rows]) + "\n"


def rate_rows(runs: Mapping[str, dict]) -> list[dict]:
    """Every rate of every run as one flat row (the CSV ``eval compare`` writes): method, column,
    rate, successes, n, low, high (fractions; empty where the run has no count), then each failure
    stage's count and share."""
    rows = []
    for method, metrics in runs.items():
        for column, (group, key) in COLUMNS:
            count = metrics.get("intervals", {}).get(group, {}).get(key) or {}
            rows.append(
                {
                    "method": method,
                    "metric": column,
                    "rate": metrics.get(group, {}).get(key),
                    "successes": count.get("successes"),
                    "n": count.get("n"),
                    "low": count.get("low"),
                    "high": count.get("high"),
                }
            )
        for stage, (failed, share) in failure_shares(metrics).items():
            rows.append(
                {
                    "method": method,
                    "metric": f"failed at {stage}",
                    "rate": share,
                    "successes": failed,
                    "n": metrics.get("episodes", 0),
                    "low": None,
                    "high": None,
                }
            )
    return rows


def write_csv(runs: Mapping[str, dict], path: str | Path) -> Path:
    import csv

    rows = rate_rows(runs)
    path = Path(path)
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]) if rows else ["method"])
        writer.writeheader()
        writer.writerows({k: "" if v is None else v for k, v in row.items()} for row in rows)
    return path


_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
}


def latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in str(text))


def latex_table(runs: Mapping[str, dict]) -> str:
    """A booktabs ``tabular`` of the rate table for a paper: each cell the rate in % over its
    ``(successes/n, 95 % interval)`` in small type; needs ``\\usepackage{booktabs}``."""
    columns = [(name, where) for name, where in COLUMNS if name != "Average"]
    lines = [
        r"\begin{tabular}{l" + "c" * len(columns) + "r}",
        r"\toprule",
        "Method & " + " & ".join(latex_escape(name) for name, _ in columns) + r" & Episodes \\",
        r"\midrule",
    ]
    for method, metrics in runs.items():
        cells = []
        for _, (group, key) in columns:
            value = metrics.get(group, {}).get(key)
            count = metrics.get("intervals", {}).get(group, {}).get(key) or {}
            if value is None:
                cells.append("--")
            elif count.get("low") is None:
                cells.append(_pct(value))
            else:
                cells.append(
                    rf"\shortstack{{{_pct(value)}\\\scriptsize ({count['successes']}/{count['n']}, "
                    rf"{_pct(count['low'])}--{_pct(count['high'])})}}"
                )
        lines.append(
            latex_escape(method) + " & " + " & ".join(cells) + f" & {metrics.get('episodes', 0)} " + r"\\"
        )
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


def plot_stage_rates(runs: Mapping[str, dict], path: str | Path) -> Path:
    """Grouped bar chart: the chained stage SRs (or single-task SRs) per method, with the 95 % Wilson
    interval as an error bar where the run has one."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = [
        "Pick SR",
        "Place SR",
        "FindObj",
        "Pick",
        "FindRec",
        "Overall",
        "View acc.",
        "Aff. hit",
        "Pose feas.",
    ]
    lookup = dict(COLUMNS)
    methods = list(runs)
    width = 0.8 / max(1, len(methods))
    fig, ax = plt.subplots(figsize=(max(7, 1.2 * len(names)) + 3, 4))
    for i, method in enumerate(methods):
        values, errors = [], [[], []]
        for name in names:
            group, key = lookup[name]
            value = runs[method].get(group, {}).get(key)
            values.append(np.nan if value is None else 100 * value)
            count = runs[method].get("intervals", {}).get(group, {}).get(key) or {}
            low, high = count.get("low"), count.get("high")
            known = value is not None and low is not None and high is not None
            errors[0].append(100 * (value - low) if known else 0.0)
            errors[1].append(100 * (high - value) if known else 0.0)
        ax.bar(
            np.arange(len(names)) + i * width,
            values,
            width,
            label=method,
            yerr=errors,
            capsize=2,
            error_kw={"elinewidth": 0.8, "alpha": 0.7},
        )
    ax.set_xticks(np.arange(len(names)) + width * (len(methods) - 1) / 2, names, rotation=20)
    ax.set_ylabel("% (whiskers: 95 % Wilson interval)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the bars, never over them
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_failure_breakdown(runs: Mapping[str, dict], path: str | Path) -> Path:
    """Stacked bars: each run's failed episodes by first wrong stage, as % of its episodes (so runs
    of different sizes compare), each bar labelled with its episode count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(7, 1.4 * len(runs) + 3), 3.8))
    names = list(runs)
    bottoms = [0.0] * len(runs)
    for stage in FAILURE_STAGES:
        shares = [100 * (failure_shares(runs[m])[stage][1] or 0.0) for m in names]
        ax.bar(names, shares, bottom=bottoms, label=stage)
        bottoms = [b + c for b, c in zip(bottoms, shares)]
    for i, method in enumerate(names):
        ax.annotate(
            f"n={runs[method].get('episodes', 0)}", (i, bottoms[i]), ha="center", va="bottom", fontsize=8
        )
    ax.set_ylabel("% of episodes failed (first wrong stage)")
    ax.set_ylim(0, 110)
    ax.tick_params(axis="x", labelrotation=15)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _details_markdown(metrics: dict) -> str:
    diag, lines = metrics.get("diagnostics", {}), []
    for key, value in diag.items():
        shown = "–" if value is None else (f"{value:.3f}" if isinstance(value, float) else str(value))
        lines.append(f"| {key} | {shown} |")
    latency = [f"| {stage} | {seconds:.3f} |" for stage, seconds in metrics.get("latency_s", {}).items()]
    out = "| Diagnostic | Value |\n|---|---|\n" + "\n".join(lines) + "\n"
    if latency:
        out += "\n| Stage | Mean latency (s, batched call) |\n|---|---|\n" + "\n".join(latency) + "\n"
    return out


def write_run_report(out: str | Path, method: str, outcomes: list, resolved: dict) -> dict:
    """``metrics.json``, ``report.md``, ``stage_rates.png``, ``failure_breakdown.png`` and
    ``failure_gallery.png`` of one run; returns the metrics. Episodes the generator could not build
    (``details.unavailable``) are counted, not scored."""
    import json

    from .gallery import card_name, plot_gallery
    from .metrics import compute_metrics
    from .predictions import write_json_atomic

    out = Path(out)
    scored = [o for o in outcomes if not o.details.get("unavailable")]
    metrics = compute_metrics(scored)
    metrics.update(
        method=method,
        split=resolved.get("split"),
        split_version=resolved.get("split_version"),
        unavailable=[o.key for o in outcomes if o.details.get("unavailable")],
        episode_keys=[o.key for o in scored],
    )
    write_json_atomic(out / "metrics.json", metrics)
    runs = {method: metrics}
    plot_stage_rates(runs, out / "stage_rates.png")
    plot_failure_breakdown(runs, out / "failure_breakdown.png")
    failed = [o for o in scored if not o.success and (out / "cards" / card_name(o.key)).exists()]
    gallery = plot_gallery(
        [
            (out / "cards" / card_name(o.key), f"{o.key}: {o.failure_stage}: {o.failure_reason[:90]}")
            for o in failed[:8]
        ],
        out / "failure_gallery.png",
    )
    text = [
        f"# Benchmark: {method} on {resolved.get('split')} (split v{resolved.get('split_version')})",
        "",
        f"{metrics['episodes']} episodes scored"
        + (f", {len(metrics['unavailable'])} unavailable" if metrics["unavailable"] else "")
        + ". Success rates in %; FindObj/Pick/FindRec/Overall/Average are chained over pick-and-place episodes "
        "(OVMM convention). Each rate: % (successes/n, 95 % Wilson interval).",
        "",
        markdown_table(runs),
        "## Failures by first wrong stage",
        "",
        failure_table(runs),
        "## Diagnostics",
        "",
        _details_markdown(metrics),
        "![stage success rates](stage_rates.png)",
        "",
        "![failure breakdown](failure_breakdown.png)",
        "",
    ]
    if gallery is not None:
        text += ["![failure gallery](failure_gallery.png)", ""]
    text += ["## Resolved config", "", "```json", json.dumps(resolved, indent=2, sort_keys=True), "```", ""]
    (out / "report.md").write_text("\n".join(text))
    return metrics

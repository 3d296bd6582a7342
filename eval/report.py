"""Reports: the paper-layout Markdown table and PNG plots, for one run or several side by side."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path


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
    fig, ax = plt.subplots(figsize=(max(7, 1.2 * len(names)) + 3, 4))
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
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the bars, never over them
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
    metrics.update(method=method, split=resolved.get("split"), split_version=resolved.get("split_version"),
                   unavailable=[o.key for o in outcomes if o.details.get("unavailable")])
    write_json_atomic(out / "metrics.json", metrics)
    runs = {method: metrics}
    plot_stage_rates(runs, out / "stage_rates.png")
    plot_failure_breakdown(runs, out / "failure_breakdown.png")
    failed = [o for o in scored if not o.success and (out / "cards" / card_name(o.key)).exists()]
    gallery = plot_gallery([(out / "cards" / card_name(o.key), f"{o.key}: {o.failure_stage}: {o.failure_reason[:90]}")
                            for o in failed[:8]], out / "failure_gallery.png")
    text = [f"# Benchmark: {method} on {resolved.get('split')} (split v{resolved.get('split_version')})", "",
            f"{metrics['episodes']} episodes scored" + (f", {len(metrics['unavailable'])} unavailable" if metrics["unavailable"] else "")
            + ". Success rates in %; FindObj/Pick/FindRec/Overall/Average are chained over pick-and-place episodes "
            "(OVMM convention).", "", markdown_table(runs), "## Failures by first wrong stage", "", failure_table(runs),
            "## Diagnostics", "", _details_markdown(metrics),
            "![stage success rates](stage_rates.png)", "", "![failure breakdown](failure_breakdown.png)", ""]
    if gallery is not None:
        text += ["![failure gallery](failure_gallery.png)", ""]
    text += ["## Resolved config", "", "```json", json.dumps(resolved, indent=2, sort_keys=True), "```", ""]
    (out / "report.md").write_text("\n".join(text))
    return metrics


class CompareError(ValueError):
    """A folder given to ``eval compare`` holds no finished run (its ``metrics.json`` is missing or broken)."""


def _run_metrics(run_dir: Path) -> dict:
    """``run_dir/metrics.json``, written last by a finished run: a folder without it is still running
    or was stopped (``unilm-nav eval`` with the same ``--out`` resumes it)."""
    import json

    path = run_dir / "metrics.json"
    if not path.is_file():
        raise CompareError(f"{path} does not exist: {run_dir} is not a finished evaluation run "
                           "(still running, stopped, or not an --out folder of unilm-nav eval)")
    try:
        metrics = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise CompareError(f"{path} is not valid JSON: {error}") from None
    if not isinstance(metrics, dict):
        raise CompareError(f"{path} holds {type(metrics).__name__}, not a metrics object")
    return metrics


def compare_runs(run_dirs: list[str | Path], out: str | Path | None = None, folder_names: bool = False) -> str:
    """One table (and, with ``out``, ``compare.md`` and ``compare_stage_rates.png``) for several runs.

    Rows are named by each run's method, or with ``folder_names`` by its folder: a method name comes
    from ``--model``, so two checkpoints passed as ``DIR/model`` (or one registry name that later
    pointed at another model) would read the same in a figure."""
    runs = {}
    for run_dir in run_dirs:
        metrics = _run_metrics(Path(run_dir))
        name = Path(run_dir).name if folder_names else metrics.get("method") or Path(run_dir).name
        runs[name if name not in runs else f"{name} ({Path(run_dir).name})"] = metrics
    table = markdown_table(runs) + "\n" + failure_table(runs)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "compare.md").write_text("# Benchmark comparison\n\n" + table + "\n![stage success rates](compare_stage_rates.png)\n")
        plot_stage_rates(runs, out / "compare_stage_rates.png")
        plot_failure_breakdown(runs, out / "compare_failure_breakdown.png")
    return table

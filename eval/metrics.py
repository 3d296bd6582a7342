"""Benchmark metrics: pure functions of a list of ``EpisodeOutcome`` (no simulation, no I/O).

Success rates follow HomeRobot OVMM's stage-wise convention: each stage's rate counts episodes that
succeeded at that stage *and every stage before it*, over all episodes; ``Average SR`` is the mean of
the four cumulative rates (OVMM calls it partial success). Single-task episodes contribute to the
``pick`` / ``place`` rates only.

Every success rate also gets its count and a 95 % Wilson interval (``rate_intervals``, stored under
``intervals`` in ``metrics.json`` with the same group and key as the rate): one test episode is
worth several points, so a rate without its denominator cannot be read. ``Average SR`` has none: it
is a mean of four nested rates, not a proportion of trials.
"""

from __future__ import annotations

import statistics
from collections import Counter
from collections.abc import Iterable

from .outcome import FAILURE_STAGES, EpisodeOutcome
from .statistics import RateCount, count_rate

CHAINED_ORDER = ("find_obj", "pick", "find_rec", "place")  # OVMM's stages; "place" is reported as "overall"


def _rate(flags: Iterable[bool | None]) -> float | None:
    """Fraction of True among the non-None values; None when none ran."""
    return count_rate(flags).rate


def _cumulative(o: EpisodeOutcome, stages: tuple[str, ...]) -> bool:
    return all(bool(getattr(o, s)) for s in stages)


def chained_success_rates(outcomes: list[EpisodeOutcome]) -> dict[str, float | None]:
    """FindObj, Pick, FindRec, Overall and Average SR over pick-and-place episodes."""
    chained = [o for o in outcomes if o.kind == "pick_and_place"]
    if not chained:
        return {"find_obj": None, "pick": None, "find_rec": None, "overall": None, "average": None}
    counts = _chained_counts(chained)
    result = {name: count.rate for name, count in counts.items()}
    result["average"] = sum(result.values()) / 4
    return result


def _chained_counts(chained: list[EpisodeOutcome]) -> dict[str, RateCount]:
    """Per OVMM stage, the pick-and-place episodes that passed it and every stage before it."""
    names = ("find_obj", "pick", "find_rec", "overall")
    return {
        name: count_rate(_cumulative(o, CHAINED_ORDER[: i + 1]) for o in chained)
        for i, name in enumerate(names)
    }


def _task_counts(outcomes: list[EpisodeOutcome]) -> dict[str, RateCount]:
    return {
        "pick": count_rate(o.success for o in outcomes if o.kind == "pick"),
        "place": count_rate(o.success for o in outcomes if o.kind == "place"),
        "place_relational": count_rate(o.success for o in outcomes if o.kind == "place" and o.relational),
        "all": count_rate(o.success for o in outcomes),
    }


def task_success_rates(outcomes: list[EpisodeOutcome]) -> dict[str, float | None]:
    """Success rate of single-task episodes by kind, and of relational place episodes."""
    return {name: count.rate for name, count in _task_counts(outcomes).items()}


_DIAGNOSTIC_FIELDS = (
    "view_correct",
    "affordance_hit",
    "affordance_pixel_error",
    "pose_feasible",
    "pose_distance_to_feasible",
)


def _diagnostic_rows(outcomes: list[EpisodeOutcome]) -> list[dict]:
    """One row per leg: a chained episode's two leg records, else the outcome's own fields."""
    rows = []
    for o in outcomes:
        if o.kind == "pick_and_place" and o.legs:
            rows += [{f: leg.get(f) for f in _DIAGNOSTIC_FIELDS} for leg in o.legs]
        else:
            rows.append({f: getattr(o, f) for f in _DIAGNOSTIC_FIELDS})
    return rows


def diagnostics(outcomes: list[EpisodeOutcome]) -> dict[str, float | None]:
    """Per-stage diagnostics over legs: view accuracy, affordance hit rate and pixel error, pose
    feasibility and distance to the nearest feasible pose; parse failures and retries per episode."""
    rows = _diagnostic_rows(outcomes)
    errors = [r["affordance_pixel_error"] for r in rows if r["affordance_pixel_error"] is not None]
    distances = [r["pose_distance_to_feasible"] for r in rows if r["pose_distance_to_feasible"] is not None]
    return {
        "view_accuracy": _rate(r["view_correct"] for r in rows),
        "affordance_hit_rate": _rate(r["affordance_hit"] for r in rows),
        "affordance_pixel_error_median": statistics.median(errors) if errors else None,
        "pose_feasibility": _rate(r["pose_feasible"] for r in rows),
        "pose_distance_to_feasible_median_m": statistics.median(distances) if distances else None,
        "parse_failures_per_episode": (sum(o.parse_failures for o in outcomes) / len(outcomes))
        if outcomes
        else None,
        "retries_per_episode": (sum(o.retries for o in outcomes) / len(outcomes)) if outcomes else None,
    }


def _diagnostic_counts(outcomes: list[EpisodeOutcome]) -> dict[str, RateCount]:
    rows = _diagnostic_rows(outcomes)
    return {
        "view_accuracy": count_rate(r["view_correct"] for r in rows),
        "affordance_hit_rate": count_rate(r["affordance_hit"] for r in rows),
        "pose_feasibility": count_rate(r["pose_feasible"] for r in rows),
    }


def rate_intervals(outcomes: list[EpisodeOutcome]) -> dict[str, dict[str, dict]]:
    """``metrics.json``'s ``intervals``: for every success rate, under the same group and key as the
    rate itself, ``{"successes", "n", "low", "high"}`` (the 95 % Wilson bounds as fractions; ``None``
    when ``n`` is 0). Chained rates count pick-and-place episodes, diagnostics count legs."""
    chained = [o for o in outcomes if o.kind == "pick_and_place"]
    groups = {
        "chained": _chained_counts(chained),
        "success_rates": _task_counts(outcomes),
        "diagnostics": _diagnostic_counts(outcomes),
    }
    return {
        group: {key: count.to_dict() for key, count in counts.items()} for group, counts in groups.items()
    }


def failure_breakdown(outcomes: list[EpisodeOutcome]) -> dict[str, int]:
    """How many failed episodes each stage was first to break (the paper's error analysis, automatic)."""
    counts = Counter(o.failure_stage for o in outcomes if not o.success and o.failure_stage)
    return {stage: counts.get(stage, 0) for stage in FAILURE_STAGES}


def latency(outcomes: list[EpisodeOutcome]) -> dict[str, float]:
    """Mean seconds per stage over the episodes where the stage ran."""
    stages = sorted({s for o in outcomes for s in o.stage_latency_s})
    return {
        s: statistics.fmean(o.stage_latency_s[s] for o in outcomes if s in o.stage_latency_s) for s in stages
    }


def compute_metrics(outcomes: list[EpisodeOutcome]) -> dict:
    """Everything ``metrics.json`` holds, for one method's run."""
    return {
        "episodes": len(outcomes),
        "success_rates": task_success_rates(outcomes),
        "chained": chained_success_rates(outcomes),
        "diagnostics": diagnostics(outcomes),
        "failure_breakdown": failure_breakdown(outcomes),
        "latency_s": latency(outcomes),
        "intervals": rate_intervals(outcomes),
    }

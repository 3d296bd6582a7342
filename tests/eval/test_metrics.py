"""Metrics on a hand-built set of outcomes, checked against numbers worked out by hand."""

from __future__ import annotations

import pytest
from unilm_nav.eval.metrics import compute_metrics
from unilm_nav.eval.outcome import EpisodeOutcome


def _o(key, kind, success, **kw):
    return EpisodeOutcome(key=key, method="m", robot="stretch", kind=kind, success=success, **kw)


OUTCOMES = [
    _o(
        "a",
        "pick_and_place",
        True,
        find_obj=True,
        pick=True,
        find_rec=True,
        place=True,
        view_correct=True,
        affordance_hit=True,
        affordance_pixel_error=4.0,
        pose_feasible=True,
        stage_latency_s={"view_selection": 1.0},
    ),
    _o(
        "b",
        "pick_and_place",
        False,
        find_obj=True,
        pick=True,
        find_rec=True,
        place=False,
        failure_stage="base_pose",
        view_correct=True,
        affordance_hit=True,
        affordance_pixel_error=10.0,
        pose_feasible=False,
        retries=2,
        stage_latency_s={"view_selection": 3.0},
    ),
    _o(
        "c",
        "pick_and_place",
        False,
        find_obj=True,
        pick=False,
        find_rec=True,
        place=True,
        failure_stage="affordance",
        view_correct=False,
        affordance_hit=False,
        affordance_pixel_error=80.0,
        parse_failures=1,
    ),
    _o("d", "pick_and_place", False, find_obj=False, failure_stage="navigation"),
    _o("e", "pick", True, view_correct=True, affordance_hit=True),
    _o("f", "place", False, relational=True, failure_stage="affordance", affordance_hit=False),
    _o("g", "place", True, relational=False),
]


def test_chained_rates_condition_on_every_earlier_stage():
    chained = compute_metrics(OUTCOMES)["chained"]
    # 4 chained episodes: find_obj a,b,c; pick a,b (c failed pick); find_rec a,b; overall a.
    assert chained["find_obj"] == 3 / 4 and chained["pick"] == 2 / 4 and chained["find_rec"] == 2 / 4
    assert chained["overall"] == 1 / 4
    assert chained["average"] == pytest.approx((3 + 2 + 2 + 1) / 16)


def test_task_rates_diagnostics_breakdown_latency():
    metrics = compute_metrics(OUTCOMES)
    rates = metrics["success_rates"]
    assert rates["pick"] == 1.0 and rates["place"] == 0.5 and rates["place_relational"] == 0.0
    assert rates["all"] == 3 / 7
    diag = metrics["diagnostics"]
    assert diag["view_accuracy"] == 3 / 4 and diag["affordance_hit_rate"] == 3 / 5
    assert diag["affordance_pixel_error_median"] == 10.0 and diag["pose_feasibility"] == 0.5
    assert diag["retries_per_episode"] == 2 / 7 and diag["parse_failures_per_episode"] == 1 / 7
    assert metrics["failure_breakdown"] == {
        "navigation": 1,
        "view_selection": 0,
        "affordance": 2,
        "base_pose": 1,
        "manipulation": 0,
    }
    assert metrics["latency_s"] == {"view_selection": 2.0}


def test_empty_and_bad_outcomes():
    assert compute_metrics([])["chained"]["overall"] is None
    with pytest.raises(ValueError, match="failure_stage"):
        _o("x", "pick", False, failure_stage="lunch")

"""The base-pose probe on a real checkpoint and real data_gen records: every figure in range, and the
distance to the feasible set measured against the label's own poses."""

from __future__ import annotations

import json
import math

import pytest

from lab.pose_probe import distance_to_feasible, lines, main, run

pytest.importorskip("mujoco")


def test_distance_to_feasible_uses_the_reachable_poses():
    label = {"feasible": {"poses_local": [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]], "reachable": [False, True]}}
    assert distance_to_feasible(label, 1.0, 0.0) == pytest.approx(math.hypot(1.0, 2.0))
    assert distance_to_feasible({"feasible": {"poses_local": [[1.0, 0.0, 0.0]]}}, 1.0, 0.5) == pytest.approx(
        0.5
    )
    assert distance_to_feasible({}, 0.0, 0.0) is None


def test_the_probe_of_the_default_model_on_generated_records(scene_records, tmp_path):
    pose_records = scene_records
    from unilm_nav.finetune.data import load_split

    split = next(
        s
        for s in ("val", "train")
        if any(r["stage"] == "base_pose" for r in load_split(pose_records, s, required=False) or [])
    )
    report = run("unilm-nav-tiny", pose_records, split=split, records=4)
    assert report.records >= 1 and report.unparsed == 0  # constrained decoding: every answer parses
    assert report.median_distance_to_feasible_m is not None and report.median_distance_to_feasible_m >= 0
    assert 0.0 <= report.within_0_1_m <= report.within_0_25_m <= 1.0
    assert all(v >= 0 for v in report.answer_spread_m + report.target_spread_m)
    assert len(lines(report)) == 3
    out = tmp_path / "pose.json"
    assert (
        main(
            [
                "--model",
                "unilm-nav-tiny",
                "--data",
                pose_records,
                "--split",
                split,
                "--records",
                "2",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert json.loads(out.read_text())["records"] >= 1

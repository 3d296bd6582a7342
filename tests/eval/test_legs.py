"""``unilm-nav eval legs``: the per-robot leg counts of a real oracle run agree with its episodes."""

from __future__ import annotations

import json

import pytest
from unilm_nav.eval.legs import LegsError, count_legs, legs_table
from unilm_nav.eval.methods import MethodConfig
from unilm_nav.eval.runner import EvalConfig, run


def test_counts_of_an_oracle_run_agree_with_its_predictions(tmp_path):
    from unilm_nav.eval.episodes import EpisodeSettings

    out = tmp_path / "oracle"
    run(
        EvalConfig(
            method=MethodConfig(baseline="oracle"),
            out=str(out),
            split="smoke",
            episodes=None,  # all 8: both robots, every cell
            batch=4,
            settings=EpisodeSettings(image_scale=0.5),
            progress=False,
        )
    )
    rows = [json.loads(line) for line in (out / "predictions.jsonl").read_text().splitlines()]
    per_leg, per_chain = count_legs(out)
    assert sum(c.legs for c in per_leg) == sum(len(r["legs"]) for r in rows)
    assert sum(c.success for c in per_leg) == sum(bool(leg["success"]) for r in rows for leg in r["legs"])
    assert {(c.robot, c.kind) for c in per_leg} == {
        (robot, kind) for robot in ("stretch", "b2z1") for kind in ("pick", "place")
    }
    for c in per_leg:  # the oracle answers the labels: every acceptable-view, hit and pose count is full
        assert c.view_ok == c.hit == c.pose_ok == c.legs
    chained = [r for r in rows if r["kind"] == "pick_and_place" and r["legs"]]
    expected = {
        robot: (
            sum(r["robot"] == robot for r in chained),
            sum(r["success"] for r in chained if r["robot"] == robot),
        )
        for robot in {r["robot"] for r in chained}
    }
    assert {c.robot: (c.episodes, c.both) for c in per_chain} == expected and len(expected) == 2
    table = legs_table([out])
    assert "| oracle | stretch | pick |" in table and "pick-and-place episodes" in table


def test_a_missing_or_torn_predictions_file_is_named(tmp_path):
    with pytest.raises(LegsError, match="predictions.jsonl is missing"):
        count_legs(tmp_path)
    (tmp_path / "predictions.jsonl").write_text('{"robot": "stretch", "legs": []}\n{"robot": "str')
    with pytest.raises(LegsError, match="line 2"):
        count_legs(tmp_path)


def test_the_cli_names_a_folder_without_predictions(tmp_path, capsys):
    from unilm_nav.engine.cli import main

    assert main(["eval", "legs", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"unilm-nav eval: {tmp_path}/predictions.jsonl is missing")

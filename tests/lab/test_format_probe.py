"""The unconstrained format probe on real checkpoints: the embedded default writes the base-pose
format by itself but, since its pose drill, not the other two (the regression its model card names;
the recipe's optional format step fixes it), and the probe's exit status and failures say so."""

from __future__ import annotations

import json

import pytest

from lab.format_probe import STAGES, lines, main, run


@pytest.mark.slow
def test_the_default_model_writes_the_pose_format_only_and_the_probe_exits_one(tmp_path):
    out = tmp_path / "formats.json"
    assert main(["--model", "unilm-nav-tiny", "--out", str(out)]) == 1
    report = json.loads(out.read_text())
    assert report["asked"] == 4 and report["parsed"]["base_pose"] == 4
    assert report["parsed"]["view_selection"] < 4 and report["parsed"]["affordance"] < 4
    assert set(report["failures"]) == {"view_selection", "affordance"}


def test_an_untrained_checkpoint_fails_the_probe_with_its_texts(tiny_qwen3_vl):
    report = run(tiny_qwen3_vl, robots=("stretch",), tasks=("pick",), max_new_tokens=8)
    assert report.asked == 1 and sum(report.parsed.values()) < len(STAGES)
    assert report.failures and all(texts for texts in report.failures.values())
    assert "failed" in "\n".join(lines(report))

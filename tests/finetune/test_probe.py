"""The image-use probe: its linear probe finds what is there and nothing else, and a real run on the
tiny checkpoint reports every measurement in range and writes its JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest
from unilm_nav.finetune.probe import ProbeConfig, linear_probe_accuracy, run
from unilm_nav.finetune.synthetic import SyntheticConfig, write_synthetic_records


def test_linear_probe_reads_a_linear_code_and_not_noise():
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 10, 400)
    code = np.eye(10)[labels] @ rng.normal(size=(10, 32)) + 0.1 * rng.normal(size=(400, 32))
    assert linear_probe_accuracy(code, labels) > 0.9
    assert linear_probe_accuracy(rng.normal(size=(400, 32)), labels) < 0.3
    # the same code hidden in directions 1e-4 as wide as one big nuisance direction: standardising
    # finds it, the raw fit (what gradient descent on the model faces) does far worse
    nuisance = rng.normal(size=(400, 1)) * 100.0
    faint = np.hstack([nuisance, 1e-2 * code])
    assert linear_probe_accuracy(faint, labels) > 0.9
    assert linear_probe_accuracy(faint, labels, standardise=False) < 0.5


def test_linear_probe_needs_a_held_out_part():
    with pytest.raises(ValueError, match="at least 4"):
        linear_probe_accuracy(np.zeros((2, 3)), np.zeros(2, dtype=int))


def test_probe_of_the_tiny_checkpoint(tiny_qwen3_vl, tmp_path):
    data = write_synthetic_records(tmp_path / "d", SyntheticConfig(train=12, val=8, image_size=(96, 64)))
    out = tmp_path / "probe.json"
    report = run(ProbeConfig(model=tiny_qwen3_vl, data=str(data), split="val", records=8, out=str(out)))
    assert report.records == 8
    for value in (report.attention_mass, report.attention_mass_rolled, report.probe_target_hidden,
                  report.probe_target_hidden_raw, report.probe_target_value, report.probe_head_output, report.digit_accuracy,
                  report.digit_accuracy_rolled, report.first_digit_majority, report.first_digit_accuracy,
                  report.first_digit_accuracy_rolled):
        assert 0.0 <= value <= 1.0
    assert json.loads(out.read_text())["records"] == 8
    assert len(report.lines()) == 5 and report.target_hidden_spread >= 1.0


def test_probe_refuses_a_split_without_affordance_records(tiny_qwen3_vl, tmp_path):
    data = write_synthetic_records(tmp_path / "v", SyntheticConfig(train=4, val=4, stages=("view_selection",)))
    with pytest.raises(ValueError, match="affordance records"):
        run(ProbeConfig(model=tiny_qwen3_vl, data=str(data), split="val"))

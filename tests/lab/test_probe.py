"""The image-use probe: its linear probe finds what is there and nothing else, and a real run on the
tiny checkpoint reports every measurement in range and writes its JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest
from unilm_nav.finetune.synthetic import SyntheticConfig, write_synthetic_records

from lab.probe import ProbeConfig, linear_probe_accuracy, run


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
    for value in (
        report.attention_mass,
        report.attention_mass_rolled,
        report.probe_target_hidden,
        report.probe_target_hidden_raw,
        report.probe_target_value,
        report.probe_head_output,
        report.digit_accuracy,
        report.digit_accuracy_rolled,
        report.first_digit_majority,
        report.first_digit_accuracy,
        report.first_digit_accuracy_rolled,
        report.attention_on_colour,
    ):
        assert 0.0 <= value <= 1.0
    assert json.loads(out.read_text())["records"] == 8
    assert len(report.lines()) == 8 and report.target_hidden_spread >= 1.0
    # every synthetic record is a pick naming a palette colour; its square is a small part of the image
    assert report.colour_records == 8 and 0.0 < report.colour_token_share < 0.5
    assert report.region_records == 0  # synthetic labels have no region box


@pytest.mark.slow
def test_probe_measures_the_attention_on_the_label_region(tiny_qwen3_vl, tmp_path, region_boxed):
    """On records with region boxes, the probe reports the head's attention on the box's tokens: at
    least its attention on the pixel's token (a subset), and a larger box a larger share of the image."""
    data = write_synthetic_records(tmp_path / "d", SyntheticConfig(train=4, val=6, image_size=(128, 96)))
    reports = {
        half: run(
            ProbeConfig(
                model=tiny_qwen3_vl,
                split="val",
                records=6,
                data=str(region_boxed(data, tmp_path / f"box{half}", "val", half)),
            )
        )
        for half in (8, 40, 400)
    }
    for report in reports.values():
        assert report.region_records == 6 and 0.0 < report.region_token_share <= 1.0
        assert report.attention_mass - 1e-6 <= report.attention_on_region <= 1.0 + 1e-6
        assert 0.0 <= report.top_token_in_region <= 1.0 and 0.0 <= report.readout_in_region <= 1.0
    assert reports[40].region_token_share > reports[8].region_token_share
    assert reports[40].attention_on_region >= reports[8].attention_on_region - 1e-6
    # a box over the whole image: every token is the region's and every readout point lies in it
    whole = reports[400]
    assert whole.region_token_share == pytest.approx(1.0)
    assert whole.top_token_in_region == 1.0 and whole.readout_in_region == 1.0


def test_the_named_colour_mask_holds_the_target_and_not_the_distractors(tmp_path):
    from unilm_nav.finetune.data import load_split
    from unilm_nav.finetune.samples import label_of, record_text

    from lab.probe import named_colour_mask
    from lab.vision_pretrain import palette_names, token_palette

    data = write_synthetic_records(
        tmp_path / "d",
        SyntheticConfig(train=2, val=10, image_size=(128, 96), distractors=(2, 2), size_range=(0.15, 0.2)),
    )
    for row in load_split(str(data), "val"):
        image = np.asarray(record_text(row).images[0])
        mask = named_colour_mask(row, image, 3, 4)
        u, v = label_of(row)["pixel"]
        assert mask[int(v / 96 * 3) * 4 + int(u / 128 * 4)], row["prompt"]  # the labelled square's token
        # exactly the tokens with >= 10 % of the prompt's colour word, and not the whole image
        word = row["prompt"].split("pick up the ")[1].split()[0]
        share = token_palette(image, 3, 4)[:, palette_names().index(word)] ** 2
        assert (mask == (share >= 0.1 - 1e-6)).all() and mask.sum() < 12, (word, share)
    assert (
        named_colour_mask({"stage": "view_selection", "task_kind": "pick", "prompt": ""}, image, 3, 4) is None
    )


def test_probe_refuses_a_split_without_affordance_records(tiny_qwen3_vl, tmp_path):
    data = write_synthetic_records(
        tmp_path / "v", SyntheticConfig(train=4, val=4, stages=("view_selection",))
    )
    with pytest.raises(ValueError, match="affordance records"):
        run(ProbeConfig(model=tiny_qwen3_vl, data=str(data), split="val"))

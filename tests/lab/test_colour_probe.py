"""The colour-word probe on real synthetic records: the pixel palette finds the named square's token,
a model without the palette code reports no vision-tower figure, one with it does."""

from __future__ import annotations

import pytest
from unilm_nav.finetune.synthetic import SyntheticConfig, write_synthetic_records

from lab.colour_probe import run


def test_the_colour_word_finds_the_named_square_from_its_pixels(tiny_qwen3_vl, tmp_path):
    data = write_synthetic_records(
        tmp_path / "d",
        SyntheticConfig(train=2, val=12, image_size=(128, 96), distractors=(1, 2), size_range=(0.15, 0.2)),
    )
    report = run(tiny_qwen3_vl, str(data), "val")
    assert report.records == 12 and report.skipped == 0
    # one square of the named colour (distractors differ in colour): its token has the largest share
    # unless the square straddles tokens and a neighbour holds more of it
    assert report.pixels >= 0.75
    assert report.chance == pytest.approx(1 / 12)  # 128 x 96 -> a 4 x 3 grid of 32-px tokens
    assert report.vision_tower is None  # the fixture's vision tower never learned the palette code
    assert report.region_records == 0 and report.token_centre_in_region is None  # no region boxes


def test_the_token_grid_ceiling_on_region_boxes(tiny_qwen3_vl, tmp_path, region_boxed):
    """With region boxes: a box covering the image holds every token centre; a box of +-5 px around
    the pixel (smaller than a 16-px quarter token) misses some of both."""
    data = write_synthetic_records(tmp_path / "d", SyntheticConfig(train=2, val=12, image_size=(128, 96)))
    whole = run(tiny_qwen3_vl, str(region_boxed(data, tmp_path / "whole", "val", 400)), "val")
    assert (
        whole.region_records == 12 and whole.token_centre_in_region == whole.subcell_centre_in_region == 1.0
    )
    tight = run(tiny_qwen3_vl, str(region_boxed(data, tmp_path / "tight", "val", 5)), "val")
    assert (
        tight.region_records == 12
        and tight.token_centre_in_region < 1.0
        and tight.subcell_centre_in_region < 1.0
    )


def test_centre_in_box_is_the_cell_centre():
    from lab.colour_probe import centre_in_box

    # a 2 x 2 grid over 100 x 60: the pixel (10, 50) is in the cell centred at (25, 45)
    assert centre_in_box((10, 50), (100, 60), (2, 2), (20, 40, 30, 50))
    assert not centre_in_box((10, 50), (100, 60), (2, 2), (0, 40, 20, 59))
    assert centre_in_box((99.9, 59.9), (100, 60), (2, 2), (75, 45, 75, 45))  # the last cell, a 1-px box


@pytest.mark.slow
def test_a_palette_model_reports_its_vision_tower_and_it_learns_the_lookup(tmp_path):
    from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

    from lab.vision_pretrain import VisionPretrainConfig
    from lab.vision_pretrain import run as pretrain

    model = make_tiny_checkpoint(tmp_path / "wide", TinyConfig(arch="qwen3_vl", text_hidden=96, text_heads=3))
    data = write_synthetic_records(
        tmp_path / "d",
        SyntheticConfig(train=32, val=12, image_size=(128, 96), distractors=(1, 2), size_range=(0.15, 0.2)),
    )
    figures = {}
    for steps in (1, 120):
        pretrain(
            VisionPretrainConfig(
                model=str(model),
                data=str(data),
                out=str(tmp_path / f"pre{steps}"),
                steps=steps,
                batch_size=8,
                lr=3e-3,
                objective="palette",
            )
        )
        figures[steps] = run(str(tmp_path / f"pre{steps}"), str(data), "val").vision_tower
    assert None not in figures.values()
    # trained on the palette code, the tower's own "colour word" dimension finds the named square
    assert figures[120] >= 0.75 and figures[120] > figures[1], figures


def test_data_without_colour_words_is_refused(tiny_qwen3_vl, tmp_path):
    data = write_synthetic_records(
        tmp_path / "d", SyntheticConfig(train=2, val=2, stages=("view_selection",), image_size=(128, 96))
    )
    with pytest.raises(ValueError, match="no pick affordance record"):
        run(tiny_qwen3_vl, str(data), "val")

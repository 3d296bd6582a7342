"""Vision-only pretraining on a real tiny checkpoint: targets by construction, only vision weights
move, the heads learn, and the output folder loads through the engine's resolver."""

from __future__ import annotations

import json

import numpy as np
import pytest
from safetensors.torch import load_file
from unilm_nav.finetune.synthetic import SHAPES, SyntheticConfig, write_synthetic_records

from lab.vision_pretrain import (
    CODE_GRID,
    DIGIT_BINS,
    VisionPretrainConfig,
    code_targets,
    code_width,
    digit_shares,
    palette_names,
    pixel_palette_index,
    pretraining_images,
    run,
    token_colours,
    token_digit_positions,
    token_palette,
    token_targets,
)


def test_token_targets_name_grid_cells_and_the_colour_at_their_centre():
    image = np.full((64, 96, 3), 120, dtype=np.uint8)
    image[32:64, 32:64] = SHAPES[2][1]  # the cell at row 1, col 1 of a 2 x 3 grid of 32-px cells
    targets = token_targets(image, 2, 3)
    assert [t[:2] for t in targets] == [(r, c) for r in range(2) for c in range(3)]
    assert [t[2] for t in targets] == [0, 0, 0, 0, 3, 0]


def test_config_refuses_no_steps():
    with pytest.raises(ValueError, match="steps"):
        VisionPretrainConfig(model="m", data="d", out="o", steps=0)


def test_config_refuses_an_unknown_objective():
    with pytest.raises(ValueError, match="objective"):
        VisionPretrainConfig(model="m", data="d", out="o", objective="contrastive")


def test_code_targets_are_one_hot_row_column_and_colour_at_the_scale():
    import torch

    code = code_targets(torch.tensor([[0, 2, 0], [1, 40, 3]]), width=64, scale=4.0)
    assert code.shape == (2, 64)
    assert code[0].nonzero().flatten().tolist() == [0, CODE_GRID + 2, 2 * CODE_GRID]
    # a column past the code's grid is clipped to its last cell, not wrapped into the colour block
    assert code[1].nonzero().flatten().tolist() == [1, 2 * CODE_GRID - 1, 2 * CODE_GRID + 3]
    assert set(code.unique().tolist()) == {0.0, 4.0}


def test_token_colours_are_sub_cell_means_in_raster_order():
    image = np.zeros((64, 96, 3), dtype=np.uint8)  # a 2 x 3 grid of 32-px tokens, 16-px sub-cells
    image[32:48, 48:64] = 255  # token (1, 1), its top-right sub-cell (sub-cell 1)
    colours = token_colours(image, 2, 3)
    assert colours.shape == (6, 12)
    lit = np.argwhere(colours > 0)
    assert lit.tolist() == [[4, 3], [4, 4], [4, 5]]  # token 4 = row 1, col 1; sub-cell 1, all of R, G, B
    assert np.allclose(colours[colours <= 0], -1.0)


def test_pixel_palette_index_names_shaded_colours_by_their_chromaticity():
    from unilm_nav.data_gen.scenes.parts import PALETTE

    names = palette_names()
    for name in ("red", "blue", "green", "yellow", "purple", "orange", "pink", "teal"):
        for shade in (0.55, 0.8, 1.0):  # shading darkens a rendered colour and keeps its hue
            rgb = np.array([[[round(255 * min(1.0, c * shade)) for c in PALETTE[name]]]], np.uint8)
            assert names[pixel_palette_index(rgb)[0, 0]] == name, (name, shade)
    # every synthetic square's colour is the palette colour its name says ("the black mug" is black)
    for shape, rgb in SHAPES:
        assert names[pixel_palette_index(np.array([[rgb]], np.uint8))[0, 0]] == shape.split()[0]


def test_token_palette_is_the_root_of_each_colours_share_of_the_token():
    from unilm_nav.data_gen.scenes.parts import PALETTE

    names = palette_names()
    image = np.zeros((32, 64, 3), np.uint8)
    image[:] = [round(255 * c) for c in PALETTE["white"]]
    image[:8, 32:64] = [round(255 * c) for c in PALETTE["blue"]]  # a quarter of token 1 is blue
    palette = token_palette(image, 1, 2)
    assert palette.shape == (2, len(names))
    assert palette[0, names.index("white")] == 1.0 and palette[0].sum() == 1.0
    assert np.isclose(palette[1, names.index("blue")], 0.5)  # sqrt(1 / 4)
    assert np.isclose(palette[1, names.index("white")], np.sqrt(0.75))


def test_palette_code_puts_the_histogram_where_the_colour_class_was():
    import torch

    palette = np.zeros((1, len(palette_names())), np.float32)
    palette[0, 3] = 0.5
    code = code_targets(torch.tensor([[1, 2, 0]]), width=96, scale=4.0, palette=palette)
    assert code[0].nonzero().flatten().tolist() == [1, CODE_GRID + 2, 2 * CODE_GRID + 3]
    assert code[0, 2 * CODE_GRID + 3] == 2.0
    assert code_width("palette") == 2 * CODE_GRID + len(palette_names()) + 12
    quiet = code_targets(torch.tensor([[1, 2, 0]]), width=96, scale=4.0, palette=palette, palette_scale=1.0)
    assert (
        quiet[0, 2 * CODE_GRID + 3] == 0.5 and quiet[0, 1] == quiet[0, CODE_GRID + 2] == 4.0
    )  # position as loud


@pytest.mark.parametrize("cells", [3, 7, 8, 10, 13])
def test_digit_shares_say_which_tenths_of_the_side_a_token_covers(cells):
    shares = digit_shares(cells)
    assert shares.shape == (cells, DIGIT_BINS) and np.allclose(shares.sum(1), 1.0)
    for k in range(cells):  # the token's centre lies in a tenth it covers; tenths it does not reach get 0
        centre, start, end = (k + 0.5) / cells, k / cells, (k + 1) / cells
        assert shares[k, min(DIGIT_BINS - 1, int(centre * DIGIT_BINS))] > 0
        outside = [d for d in range(DIGIT_BINS) if (d + 1) / DIGIT_BINS <= start or d / DIGIT_BINS >= end]
        assert np.all(shares[k, outside] == 0)
    if cells == 10:  # a 320-px side at 32 px per token: column j is digit j
        assert np.allclose(shares, np.eye(10))
    if cells == 7:  # a 224-px side: the first token covers 0-0.143, seven tenths in the first tenth
        assert np.allclose(shares[0, :2], [0.7, 0.3])


def test_digits_code_puts_the_tenths_where_the_grid_one_hots_were():
    import torch

    positions = token_digit_positions(2, 7)  # raster order: y shares, then x shares
    assert positions.shape == (14, 2, DIGIT_BINS)
    assert np.allclose(positions[8, 0], digit_shares(2)[1]) and np.allclose(
        positions[8, 1], digit_shares(7)[1]
    )
    palette = np.zeros((14, len(palette_names())), np.float32)
    code = code_targets(
        torch.zeros(14, 3, dtype=torch.long), width=96, scale=4.0, palette=palette, positions=positions
    )
    assert torch.allclose(code[8, :DIGIT_BINS], 4.0 * torch.as_tensor(digit_shares(2)[1]))
    assert torch.allclose(
        code[8, CODE_GRID : CODE_GRID + DIGIT_BINS], 4.0 * torch.as_tensor(digit_shares(7)[1])
    )
    assert (
        not code[:, DIGIT_BINS:CODE_GRID].any() and not code[:, CODE_GRID + DIGIT_BINS : 2 * CODE_GRID].any()
    )
    assert code_width("digits") == code_width("palette")


@pytest.mark.parametrize("objective", ["code", "palette", "digits"])
def test_code_objective_refuses_tokens_too_narrow_for_the_code(tmp_path, objective):
    from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

    narrow = make_tiny_checkpoint(
        tmp_path / "narrow",
        TinyConfig(arch="qwen3_vl", text_hidden=32, text_heads=1, vision_hidden=32, vision_heads=1),
    )
    data = write_synthetic_records(tmp_path / "d", SyntheticConfig(train=2, val=1, image_size=(64, 64)))
    with pytest.raises(ValueError, match=f"at least {code_width(objective)} wide"):
        run(
            VisionPretrainConfig(
                model=str(narrow), data=str(data), out=str(tmp_path / "o"), steps=1, objective=objective
            )
        )


@pytest.mark.slow
@pytest.mark.parametrize("objective", ["code", "palette", "digits"])
def test_code_objective_writes_the_code_into_the_tokens(tiny_qwen3_vl, tmp_path, objective):
    from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

    model = tiny_qwen3_vl
    if objective != "code":  # the palette code is wider than the fixture's 64-wide tokens
        model = str(
            make_tiny_checkpoint(tmp_path / "wide", TinyConfig(arch="qwen3_vl", text_hidden=96, text_heads=3))
        )
    data = write_synthetic_records(tmp_path / "d", SyntheticConfig(train=16, val=2, image_size=(128, 96)))
    # the tenths are learned more slowly than the one-hot grid (0.29 / 0.33 after 40 steps, 1.0 after 120)
    last = run(
        VisionPretrainConfig(
            model=model,
            data=str(data),
            out=str(tmp_path / "pre"),
            steps=120 if objective == "digits" else 40,
            batch_size=8,
            lr=3e-3,
            objective=objective,
        )
    )
    assert last["loss"] < 0.6 * last["first"]["loss"]
    for head in ("row_accuracy", "col_accuracy"):  # argmax of the token's own row / column block
        assert last[head] > last["first"][head] + 0.1, (head, last)


def test_pretraining_moves_only_the_vision_weights_and_learns_positions(tiny_qwen3_vl, tmp_path):
    from unilm_nav.checkpoints.resolve import resolve_checkpoint

    data = write_synthetic_records(tmp_path / "d", SyntheticConfig(train=16, val=2, image_size=(128, 96)))
    out = tmp_path / "pre"
    last = run(
        VisionPretrainConfig(
            model=tiny_qwen3_vl, data=str(data), out=str(out), steps=40, batch_size=8, lr=3e-3
        )
    )
    assert last["step"] == 40 and last["loss"] < 0.8 * last["first"]["loss"]
    for head in ("row_accuracy", "col_accuracy"):
        assert last[head] > last["first"][head] + 0.1, (head, last)
    before = load_file(str(resolve_checkpoint(tiny_qwen3_vl).path / "model.safetensors"))
    after = load_file(str(out / "model.safetensors"))
    assert before.keys() == after.keys()
    moved = {k for k in before if not (before[k] == after[k]).all()}
    assert moved and all(".visual." in f".{k}" for k in moved)
    assert resolve_checkpoint(str(out)).arch == "qwen3_vl"
    assert json.loads((out / "vision_pretrain.json").read_text())["last"]["step"] == 40
    assert not (tmp_path / "pre.partial").exists()


def test_pretraining_images_come_equally_from_each_folder(tmp_path):
    wide = write_synthetic_records(tmp_path / "wide", SyntheticConfig(train=20, val=1, image_size=(128, 96)))
    tall = write_synthetic_records(tmp_path / "tall", SyntheticConfig(train=5, val=1, image_size=(96, 128)))
    cfg = VisionPretrainConfig(model="m", data=str(wide), out="o", records=7, more_data=(str(tall),))
    shapes = [np.asarray(image).shape[:2] for image in pretraining_images(cfg)]
    assert shapes == [(96, 128)] * 4 + [(128, 96)] * 3  # 7 split 4 + 3, in folder order
    alone = pretraining_images(VisionPretrainConfig(model="m", data=str(wide), out="o", records=7))
    assert len(alone) == 7 and all(np.asarray(image).shape[:2] == (96, 128) for image in alone)

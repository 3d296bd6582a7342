"""Vision-only pretraining on a real tiny checkpoint: targets by construction, only vision weights
move, the heads learn, and the output folder loads through the engine's resolver."""

from __future__ import annotations

import json

import numpy as np
import pytest
from safetensors.torch import load_file
from unilm_nav.finetune.synthetic import SHAPES, SyntheticConfig, write_synthetic_records
from unilm_nav.finetune.vision_pretrain import VisionPretrainConfig, run, token_targets


def test_token_targets_name_grid_cells_and_the_colour_at_their_centre():
    image = np.full((64, 96, 3), 120, dtype=np.uint8)
    image[32:64, 32:64] = SHAPES[2][1]  # the cell at row 1, col 1 of a 2 x 3 grid of 32-px cells
    targets = token_targets(image, 2, 3)
    assert [t[:2] for t in targets] == [(r, c) for r in range(2) for c in range(3)]
    assert [t[2] for t in targets] == [0, 0, 0, 0, 3, 0]


def test_config_refuses_no_steps():
    with pytest.raises(ValueError, match="steps"):
        VisionPretrainConfig(model="m", data="d", out="o", steps=0)


def test_pretraining_moves_only_the_vision_weights_and_learns_positions(tiny_qwen3_vl, tmp_path):
    from unilm_nav.checkpoints.resolve import resolve_checkpoint

    data = write_synthetic_records(tmp_path / "d", SyntheticConfig(train=16, val=2, image_size=(128, 96)))
    out = tmp_path / "pre"
    last = run(VisionPretrainConfig(model=tiny_qwen3_vl, data=str(data), out=str(out), steps=40, batch_size=8, lr=3e-3))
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

"""The tiny checkpoints' vision position init: the 2-D sine-cosine table, written by make-tiny."""

from __future__ import annotations

import math

import pytest
import torch
from safetensors.torch import load_file
from unilm_nav.checkpoints.cli import MakeTinyConfig, run_make_tiny
from unilm_nav.checkpoints.tiny import TinyConfig, vision_sincos_table


def test_sincos_table_codes_column_and_row():
    table = vision_sincos_table(16, 8).reshape(4, 4, 8)
    frequency = math.pi / 4 ** (torch.arange(2) / 2)
    assert torch.allclose(table[1, 3, :2], torch.sin(3 * frequency), atol=1e-6)  # column 3
    assert torch.allclose(table[1, 3, 4:6], torch.sin(1 * frequency), atol=1e-6)  # row 1
    assert torch.allclose(table[:, 2, :4], table[0, 2, :4].expand(4, 4))  # column code ignores the row
    assert len({tuple(row.tolist()) for row in table.reshape(16, 8)}) == 16  # every cell distinct


@pytest.mark.parametrize("positions, hidden", [(15, 8), (16, 6)])
def test_sincos_table_refuses_a_non_square_grid_or_width(positions, hidden):
    with pytest.raises(ValueError, match="square"):
        vision_sincos_table(positions, hidden)


def test_sincos_needs_qwen3_vl_and_a_known_name():
    with pytest.raises(ValueError, match="qwen3_vl"):
        TinyConfig(arch="qwen2_5_vl", vision_pos_init="sincos")
    with pytest.raises(ValueError, match="normal"):
        TinyConfig(vision_pos_init="fourier")


def test_make_tiny_writes_the_table_and_keeps_the_rest_of_the_init(tmp_path):
    normal = run_make_tiny(MakeTinyConfig(arch="qwen3_vl", out=str(tmp_path / "normal")))
    sincos = run_make_tiny(
        MakeTinyConfig(arch="qwen3_vl", out=str(tmp_path / "sincos"), vision_pos_init="sincos")
    )
    a, b = load_file(str(normal / "model.safetensors")), load_file(str(sincos / "model.safetensors"))
    key = "model.visual.pos_embed.weight"
    assert torch.equal(b[key], vision_sincos_table(*b[key].shape))
    assert not torch.equal(a[key], b[key])
    assert all(torch.equal(a[k], b[k]) for k in a if k != key)

"""The vLLM backend refuses a broken checkpoint by name before its engine starts (issue 28, item 3), as
the transformers backend and ``unilm-nav tune`` do: non-finite weights, tensors missing against the
index, a truncated file. ``extra weights_check=headers`` keeps only the truncated-file check."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from test_vllm_parity import SKIP_REASON, VLLM_AVAILABLE
from unilm_nav.checkpoints.resolve import CheckpointError
from unilm_nav.engine.backends import BackendConfig, create_backend

pytestmark = [pytest.mark.vllm, pytest.mark.skipif(not VLLM_AVAILABLE, reason=SKIP_REASON)]


def _copy(model: str, tmp_path: Path) -> Path:
    folder = tmp_path / "broken"
    shutil.copytree(model, folder)
    return folder


def _poison(folder: Path, value: float) -> str:
    """One tensor of ``model.safetensors`` set to ``value``; its name."""
    import torch
    from safetensors.torch import load_file, save_file

    path = folder / "model.safetensors"
    tensors = load_file(str(path))
    name = sorted(tensors)[0]
    tensors[name] = torch.full_like(tensors[name], value)
    save_file(tensors, str(path), metadata={"format": "pt"})
    return name


def test_non_finite_weights_are_refused_naming_the_tensor(vllm_tiny_qwen3_vl, tmp_path):
    folder = _copy(vllm_tiny_qwen3_vl, tmp_path)
    name = _poison(folder, float("nan"))
    with pytest.raises(CheckpointError, match=f"{name}"):
        create_backend("vllm", BackendConfig(model=str(folder)))


def test_a_truncated_file_is_refused_by_both_checks(vllm_tiny_qwen3_vl, tmp_path):
    folder = _copy(vllm_tiny_qwen3_vl, tmp_path)
    path = folder / "model.safetensors"
    path.write_bytes(path.read_bytes()[:200])
    for mode in ("full", "headers"):
        with pytest.raises(CheckpointError, match="truncated or not a safetensors file"):
            create_backend("vllm", BackendConfig(model=str(folder), extra=(("weights_check", mode),)))

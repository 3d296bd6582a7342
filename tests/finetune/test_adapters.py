"""Adapter validation (``engine.adapters``): every way an adapter folder can be wrong is typed and named."""

from __future__ import annotations

import json
import shutil

import pytest
import torch
from safetensors.torch import load_file, save_file
from unilm_nav.engine.adapters import (
    ADAPTER_CONFIG,
    ADAPTER_WEIGHTS,
    AdapterError,
    attach_adapter,
    validate_adapter,
)
from unilm_nav.finetune.config import AdapterConfig
from unilm_nav.finetune.model import load_base_model, prepare_for_tuning

Q_PROJ_A = "base_model.model.model.language_model.layers.0.self_attn.q_proj.lora_A.weight"


def _base(tiny_qwen3_vl):
    from unilm_nav.checkpoints.resolve import resolve_checkpoint

    return load_base_model(resolve_checkpoint(tiny_qwen3_vl))


def _save_adapter(tiny_qwen3_vl, folder, **kwargs):
    torch.manual_seed(0)
    peft_model = prepare_for_tuning(_base(tiny_qwen3_vl), AdapterConfig(r=4, alpha=8, dropout=0.0, **kwargs))
    peft_model.save_pretrained(folder, safe_serialization=True)
    return folder


@pytest.fixture(scope="module")
def good_adapter(tiny_qwen3_vl, tmp_path_factory):
    return _save_adapter(tiny_qwen3_vl, tmp_path_factory.mktemp("adapters") / "good")


@pytest.fixture
def broken(good_adapter, tmp_path):
    """A fresh copy of the good adapter to damage."""
    target = tmp_path / "adapter"
    shutil.copytree(good_adapter, target)
    return target


def _edit_tensors(folder, edit):
    tensors = load_file(str(folder / ADAPTER_WEIGHTS))
    edit(tensors)
    save_file(tensors, str(folder / ADAPTER_WEIGHTS))


def test_a_good_adapter_validates_and_reports_what_it_touches(good_adapter, tiny_qwen3_vl):
    report = validate_adapter(good_adapter, _base(tiny_qwen3_vl))
    assert report.rank == 4 and report.alpha == 8
    assert len(report.language_modules) == 14 and not report.vision_modules
    assert all("language_model" in name for name in report.language_modules)


def test_missing_files_are_named(broken):
    (broken / ADAPTER_WEIGHTS).unlink()
    with pytest.raises(AdapterError, match="adapter_model.safetensors: is missing") as error:
        validate_adapter(broken)
    assert error.value.where == ADAPTER_WEIGHTS and isinstance(error.value, ValueError)
    (broken / ADAPTER_CONFIG).unlink()
    with pytest.raises(AdapterError, match="adapter_config.json: is missing"):
        validate_adapter(broken)
    with pytest.raises(AdapterError, match="does not exist"):
        validate_adapter(broken / "nowhere")


def test_a_rank_that_disagrees_with_r_names_the_tensor(broken):
    config = json.loads((broken / ADAPTER_CONFIG).read_text())
    (broken / ADAPTER_CONFIG).write_text(json.dumps({**config, "r": 8}))
    with pytest.raises(AdapterError, match="rank axis is 4, but adapter_config.json says r=8") as error:
        validate_adapter(broken)
    assert error.value.where.endswith(".lora_A.weight") or error.value.where.endswith(".lora_B.weight")


def test_a_3d_tensor_is_rejected(broken):
    _edit_tensors(broken, lambda t: t.__setitem__(Q_PROJ_A, t[Q_PROJ_A].reshape(2, 2, -1)))
    with pytest.raises(
        AdapterError, match=r"q_proj.lora_A.weight: has shape \(2, 2, 64\); LoRA tensors are 2-D"
    ):
        validate_adapter(broken)


def test_text_only_keys_without_language_model_are_rejected(broken, tiny_qwen3_vl):
    _edit_tensors(
        broken, lambda t: [t.__setitem__(k.replace("language_model.", ""), t.pop(k)) for k in list(t)]
    )
    with pytest.raises(AdapterError, match="trained on a text-only class") as error:
        validate_adapter(broken, _base(tiny_qwen3_vl))
    assert "language_model" not in error.value.where and error.value.where.startswith(
        "base_model.model.model.layers"
    )


def test_shape_mismatch_missing_partner_and_unknown_module(broken, tiny_qwen3_vl):
    model = _base(tiny_qwen3_vl)
    _edit_tensors(broken, lambda t: t.__setitem__(Q_PROJ_A, torch.zeros(4, 32)))
    with pytest.raises(AdapterError, match="has 32 input features; .*q_proj takes 64"):
        validate_adapter(broken, model)
    _edit_tensors(broken, lambda t: t.pop(Q_PROJ_A))
    with pytest.raises(AdapterError, match="q_proj.lora_A: is missing"):
        validate_adapter(broken, model)
    _edit_tensors(
        broken, lambda t: t.__setitem__(Q_PROJ_A.replace("layers.0", "layers.9"), torch.zeros(4, 64))
    )
    with pytest.raises(
        AdapterError, match="layers.9.self_attn.q_proj', which Qwen3VLForConditionalGeneration"
    ):
        validate_adapter(broken, model)


def test_vision_keys_are_allowed_but_reported(tiny_qwen3_vl, tmp_path, capsys):
    folder = _save_adapter(tiny_qwen3_vl, tmp_path / "vision", tune_vision=True, tune_merger=True)
    report = validate_adapter(folder, _base(tiny_qwen3_vl))
    assert report.vision_modules and any("visual.blocks" in m for m in report.vision_modules)
    assert any("merger" in name for name in report.full_tensors)
    assert "tunes the vision tower" in report.summary()
    attach_adapter(_base(tiny_qwen3_vl), folder)
    assert "tunes the vision tower" in capsys.readouterr().out


def test_the_engine_refuses_a_bad_adapter_before_serving(broken, tiny_qwen3_vl):
    from unilm_nav.engine.backends import BackendConfig, create_backend

    _edit_tensors(broken, lambda t: t.__setitem__(Q_PROJ_A, t[Q_PROJ_A].reshape(2, 2, -1)))
    with pytest.raises(AdapterError, match="LoRA tensors are 2-D"):
        create_backend("transformers", BackendConfig(model=tiny_qwen3_vl, adapter=str(broken), device="cpu"))

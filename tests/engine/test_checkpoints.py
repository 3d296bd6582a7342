"""Checkpoint registry and resolution: offline only, dispatch on config.json, clear errors."""

from __future__ import annotations

import json
import shutil

import pytest
from unilm_nav.checkpoints.registry import MODELS
from unilm_nav.checkpoints.resolve import CheckpointError, resolve_checkpoint
from unilm_nav.engine.formats import format_names


def test_registry_entries_are_complete():
    required = {
        "qwen3-vl-2b-instruct",
        "qwen3-vl-4b-thinking",
        "qwen3-vl-8b-instruct",
        "qwen3-vl-32b-thinking",
        "qwen3-vl-30b-a3b-instruct",
        "qwen3-vl-235b-a22b-thinking",
        "robobrain2.0-7b",
        "robobrain2.5-4b",
        "robobrain2.5-8b-nv",
        "robobrain2.5-8b-mt",
        "robobrain2.0-3b",
        "robobrain2.0-32b",
        "qwen2.5-vl-3b-instruct",
        "qwen2.5-vl-7b-instruct",
    }
    assert required <= set(MODELS)
    for entry in MODELS.values():
        assert entry.grammar in format_names(), entry.name
        assert entry.arch in {"qwen3_vl", "qwen3_vl_moe", "qwen2_5_vl"}
        assert "/" in entry.hf_id and entry.min_pixels < entry.max_pixels
        assert entry.thinking == ("thinking" in entry.name)


def test_missing_weights_say_where_to_put_them(monkeypatch, tmp_path):
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.delenv("UNILM_NAV_MODEL_DIR", raising=False)
    with pytest.raises(CheckpointError, match="hf download Qwen/Qwen3-VL-4B-Instruct"):
        resolve_checkpoint("qwen3-vl-4b-instruct")


def test_typo_in_registry_name_suggests_the_nearest(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(CheckpointError, match="Did you mean 'qwen3-vl-4b-instruct'"):
        resolve_checkpoint("qwen3-vl-4b-instrct")


def test_model_dir_env_finds_a_registry_name(monkeypatch, tmp_path, tiny_qwen3_vl):
    shutil.copytree(tiny_qwen3_vl, tmp_path / "Qwen3-VL-2B-Instruct")
    monkeypatch.setenv("UNILM_NAV_MODEL_DIR", str(tmp_path))
    resolved = resolve_checkpoint("qwen3-vl-2b-instruct")
    assert resolved.path == tmp_path / "Qwen3-VL-2B-Instruct"
    assert resolved.entry is not None and resolved.entry.hf_id == "Qwen/Qwen3-VL-2B-Instruct"


def test_dispatch_reads_config_not_path(tmp_path, tiny_qwen2_5_vl):
    misleading = tmp_path / "Qwen3-VL-looking-name"
    shutil.copytree(tiny_qwen2_5_vl, misleading)
    (misleading / "unilm_nav.json").unlink()
    resolved = resolve_checkpoint(str(misleading))
    assert resolved.arch == "qwen2_5_vl" and resolved.grammar == "qwen2.5-vl"


def test_thinking_is_read_from_the_chat_template(tmp_path, tiny_qwen3_vl, tiny_qwen3_vl_thinking):
    for source, expected in ((tiny_qwen3_vl, False), (tiny_qwen3_vl_thinking, True)):
        copy = tmp_path / f"copy-{expected}"
        shutil.copytree(source, copy)
        (copy / "unilm_nav.json").unlink()
        assert resolve_checkpoint(str(copy)).thinking is expected


def test_directory_without_config_is_rejected(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(CheckpointError, match="config.json"):
        resolve_checkpoint(str(tmp_path / "empty"))


def test_unsupported_architecture_is_named(tmp_path, tiny_qwen3_vl):
    copy = tmp_path / "llama"
    shutil.copytree(tiny_qwen3_vl, copy)
    config = json.loads((copy / "config.json").read_text())
    config["model_type"] = "llama"
    (copy / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match="model_type 'llama'"):
        resolve_checkpoint(str(copy))


def test_pickle_weights_need_an_explicit_flag(tmp_path, tiny_qwen3_vl):
    copy = tmp_path / "pickled"
    shutil.copytree(tiny_qwen3_vl, copy)
    (copy / "model.safetensors").rename(copy / "pytorch_model.bin")
    with pytest.raises(CheckpointError, match="allow-pickle-weights"):
        resolve_checkpoint(str(copy))
    assert resolve_checkpoint(str(copy), allow_pickle=True).weight_files == ("pytorch_model.bin",)


def test_incomplete_download_is_named(tmp_path, tiny_qwen3_vl):
    copy = tmp_path / "partial"
    shutil.copytree(tiny_qwen3_vl, copy)
    (copy / "model.safetensors").unlink()
    with pytest.raises(CheckpointError, match="no weights"):
        resolve_checkpoint(str(copy))

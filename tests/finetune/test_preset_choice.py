"""``tune`` without ``--preset``: the preset follows the model's size (read from ``config.json`` alone)
and what it is (embedded, RoboBrain), and the choice is printed; the data workers never outnumber the CPUs."""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from unilm_nav.engine.cli import main
from unilm_nav.finetune.data_workers import MAX_AUTO_WORKERS, available_cpus, data_workers
from unilm_nav.finetune.preset_choice import SIZED_PRESETS, choose_preset, config_parameters
from unilm_nav.finetune.presets import PRESETS

REAL = Path(__file__).parents[1] / "data" / "real_checkpoint_files"
QWEN3_VL_4B = json.loads((REAL / "qwen3_vl_4b_instruct" / "config.json").read_text())

# The text and vision sizes of the released Qwen3-VL 2B and 8B configs, on the 4B's structure.
SIZES = {
    "2B": {
        "text": dict(hidden_size=2048, num_hidden_layers=28, num_attention_heads=16, intermediate_size=6144),
        "vision": dict(out_hidden_size=2048),
        "tied": True,
    },
    "8B": {
        "text": dict(hidden_size=4096, num_hidden_layers=36, num_attention_heads=32, intermediate_size=12288),
        "vision": dict(hidden_size=1152, depth=27, intermediate_size=4304, out_hidden_size=4096),
        "tied": False,
    },
}


def _config_folder(root: Path, name: str, size: str | None) -> Path:
    """A checkpoint folder holding only ``config.json`` (no weights: the choice must not need them)."""
    config = copy.deepcopy(QWEN3_VL_4B)
    if size is not None:
        config["text_config"].update(SIZES[size]["text"])
        config["vision_config"].update(SIZES[size]["vision"])
        config["tie_word_embeddings"] = config["text_config"]["tie_word_embeddings"] = SIZES[size]["tied"]
    folder = root / name
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps(config))
    return folder


@pytest.mark.parametrize(
    ("config_dir", "model_class"),
    [
        ("qwen3_vl_4b_instruct", "Qwen3VLForConditionalGeneration"),
        ("qwen2_5_vl_7b_instruct", "Qwen2_5_VLForConditionalGeneration"),
    ],
)
def test_the_closed_form_count_matches_the_architecture_built_on_the_meta_device(config_dir, model_class):
    import transformers
    from unilm_nav.finetune.config import AdapterConfig
    from unilm_nav.finetune.memory_estimate import parameter_counts

    config = json.loads((REAL / config_dir / "config.json").read_text())
    exact, _ = parameter_counts(config, getattr(transformers, model_class), AdapterConfig(method="full"))
    assert abs(config_parameters(config) / exact - 1) < 1e-3, (config_parameters(config), exact)


@pytest.mark.parametrize(
    ("name", "size", "preset", "billions"),
    [
        ("my-2b", "2B", "lora-qwen3vl-2b", (2.0, 2.3)),
        ("my-4b", None, "lora-qwen3vl-4b", (4.3, 4.6)),
        ("my-8b", "8B", "lora-qwen3vl-8b", (8.5, 9.0)),
        ("RoboBrain2.5-4B", None, "lora-robobrain25-4b", (4.3, 4.6)),  # recognised by its folder name
        ("RoboBrain2.5-8B-NV", "8B", "lora-robobrain25-8b", (8.5, 9.0)),
    ],
)
def test_a_real_size_gets_the_preset_of_its_size_and_family(tmp_path, name, size, preset, billions):
    choice = choose_preset(str(_config_folder(tmp_path, name, size)))
    assert choice.preset == preset and billions[0] < choice.params_b < billions[1]
    assert f"{choice.params_b:.1f} B parameters (config.json)" in choice.reason


def test_tiny_models_get_the_tiny_presets(tiny_qwen3_vl, realistic_checkpoints):
    tiny = choose_preset(tiny_qwen3_vl)
    assert tiny.preset == "lora-tiny" and "below 0.5 B" in tiny.reason
    # a shrunk copy named like the real 4B is tiny: the config counts, not the folder's name
    assert choose_preset(realistic_checkpoints["Qwen3-VL-4B-Instruct"]).preset == "lora-tiny"
    embedded = choose_preset("unilm-nav-tiny")
    assert embedded.preset == "lora-default" and "adapter step" in embedded.reason
    assert choose_preset("unilm-nav-tiny-base").preset == "lora-default"


def test_every_sized_preset_is_a_preset_with_its_sizes_batch():
    for sized in SIZED_PRESETS.values():
        for _, name in sized:
            assert name in PRESETS and PRESETS[name].adapter.method == "lora"
    effective = {
        n: PRESETS[n].loop.batch_size * PRESETS[n].loop.grad_accum for _, n in SIZED_PRESETS["qwen3-vl"]
    }
    assert set(effective.values()) == {16}, "the sizes trade batch for accumulation, same effective batch"
    assert PRESETS["lora-qwen3vl-8b"].loop.batch_size < PRESETS["lora-qwen3vl-2b"].loop.batch_size
    assert all(p.data.num_workers is None for p in PRESETS.values()), "workers come from the CPUs"


def test_tune_without_preset_prints_its_choice_and_without_model_refuses(
    tiny_qwen3_vl, affordance_records, tmp_path, capsys
):
    out = tmp_path / "dry"
    argv = ["tune", "--model", tiny_qwen3_vl, "--data", affordance_records, "--out", str(out), "--dry-run"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "unilm-nav tune: preset lora-tiny: " in printed and "(--preset to choose another)" in printed
    assert "0 data workers: samples are cached" in printed and not out.exists()
    assert main(["tune", "--data", affordance_records, "--out", str(out)]) == 2
    assert "--model required" in capsys.readouterr().err
    assert main(["tune", "--list-presets"]) == 0
    listed = capsys.readouterr().out
    assert all(name in listed for name in ("lora-qwen3vl-2b", "lora-qwen3vl-8b", "lora-robobrain25-8b"))


@given(
    requested=st.none() | st.integers(0, 64),
    cached=st.booleans(),
    cpus=st.integers(1, 128),
    processes=st.integers(1, 16),
)
def test_data_workers_never_outnumber_the_cpus_of_a_process(requested, cached, cpus, processes):
    choice = data_workers(requested, cached, cpus, processes)
    share = max(1, cpus // processes)
    assert 0 <= choice.workers <= share <= cpus
    if requested is None:
        assert choice.workers == (0 if cached else min(MAX_AUTO_WORKERS, share - 1))
    else:
        assert choice.workers == min(requested, share)
        assert (f"not {requested}" in choice.reason) == (requested > share)


def test_the_cpus_are_this_process_s_affinity():
    if hasattr(os, "sched_getaffinity"):
        assert available_cpus() == len(os.sched_getaffinity(0))
    assert data_workers(None, False, cpus=2).workers == 1, "a 2-CPU machine: one worker, one for training"

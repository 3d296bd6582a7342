"""Presets, overrides, the config round trip, the data reader and the ``unilm-nav tune`` command line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from unilm_nav.engine.cli import build_parser, main
from unilm_nav.finetune.cli import overrides_from_args
from unilm_nav.finetune.config import AdapterConfig, TuneConfig, config_differences
from unilm_nav.finetune.data import DataError, load_split, split_files
from unilm_nav.finetune.presets import PRESETS, get_preset, resolve_config


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_resolves_round_trips_and_targets_the_language_model(name):
    config = get_preset(name)
    assert config.preset == name
    assert TuneConfig.from_dict(json.loads(config.to_json())) == config
    regex = config.adapter.target_regex()
    import re

    assert re.fullmatch(regex, "model.language_model.layers.3.self_attn.q_proj")
    vision = re.fullmatch(regex, "model.visual.blocks.0.mlp.gate_proj")
    if config.adapter.tune_vision:  # lora-default: the vision blocks too, deliberately
        assert vision, "tune_vision presets must reach the vision blocks"
    else:
        assert not vision, "Qwen2.5-VL's vision MLP stays frozen"
    assert not re.fullmatch(regex, "model.layers.3.self_attn.q_proj"), (
        "text-only class keys are never produced"
    )


def test_a_preset_typo_suggests_the_name_and_unknown_fields_are_named():
    with pytest.raises(KeyError, match="did you mean 'lora-qwen3vl-4b'"):
        get_preset("lora-qwen3-vl-4b")
    with pytest.raises(KeyError, match=r"unknown adapter field\(s\) \['rank'\]"):
        resolve_config("lora-tiny", {"adapter.rank": 4})
    with pytest.raises(ValueError, match="unknown stage 'affordances'"):
        resolve_config("lora-tiny", {"data.stage_weights": (("affordances", 2.0),)}).data.weights()


def test_vision_tuning_extends_the_regex_to_vision_blocks():
    import re

    regex = AdapterConfig(tune_vision=True).target_regex()
    assert re.fullmatch(regex, "model.visual.blocks.0.attn.qkv")
    assert not re.fullmatch(regex, "model.visual.merger.linear_fc1")


def test_cli_options_override_only_what_is_given():
    args = build_parser().parse_args(
        [
            "tune",
            "--data",
            "d",
            "--model",
            "m",
            "--out",
            "o",
            "--preset",
            "lora-tiny",
            "--lora-r",
            "8",
            "--max-steps",
            "3",
            "--stage-weight",
            "affordance=2",
        ]
    )
    config = resolve_config(args.preset, overrides_from_args(args))
    assert (config.adapter.r, config.adapter.alpha, config.loop.max_steps) == (8, 64.0, 3)
    assert config.data.weights()["affordance"] == 2.0 and config.model == "m" and not config.resume
    merge = build_parser().parse_args(["tune", "merge", "adapter_dir", "--out", "merged"])
    assert (merge.tune_action, merge.adapter, merge.out) == ("merge", "adapter_dir", "merged")


def test_freeze_vision_overrides_a_preset_that_tunes_the_vision_tower():
    base = ["tune", "--data", "d", "--model", "m", "--out", "o", "--preset", "scratch-tiny"]
    assert resolve_config(
        "scratch-tiny", overrides_from_args(build_parser().parse_args(base))
    ).adapter.tune_vision
    frozen = resolve_config(
        "scratch-tiny", overrides_from_args(build_parser().parse_args(base + ["--freeze-vision"]))
    )
    assert (frozen.adapter.tune_vision, frozen.adapter.tune_merger) == (False, False)
    from unilm_nav.errors import UserError

    with pytest.raises(UserError, match="--freeze-vision contradicts --tune-merger"):
        overrides_from_args(build_parser().parse_args(base + ["--freeze-vision", "--tune-merger"]))


def test_resume_only_compares_fields_that_change_the_result():
    old = resolve_config("lora-tiny", {"model": "m"})
    new = resolve_config("lora-tiny", {"model": "m", "resume": True, "loop.eval_every": 5, "adapter.r": 4})
    assert config_differences(old, new) == ["adapter.r: 32 -> 4"]


def test_the_reader_finds_split_shards_and_names_what_is_missing(affordance_records, tmp_path):
    assert [p.name for p in split_files(affordance_records, "train")] == ["train-00000.parquet"]
    assert len(load_split(affordance_records, "val")) == 2
    assert load_split(affordance_records, "test", required=False) is None
    with pytest.raises(DataError, match="no Parquet shards for split 'test'"):
        load_split(affordance_records, "test")
    with pytest.raises(DataError, match="does not exist"):
        split_files(tmp_path / "nowhere", "train")
    (tmp_path / "manifests").mkdir()
    (tmp_path / "data" / "train").mkdir(parents=True)
    (tmp_path / "data" / "train" / "shard-000010-000020.parquet").write_bytes(b"")  # no manifest: incomplete
    assert split_files(tmp_path, "train") == []
    manifest = {"files": {"train": {"path": "data/train/shard-000000-000010.parquet"}}}
    (tmp_path / "manifests" / "shard-000000-000010.json").write_text(json.dumps(manifest))
    with pytest.raises(DataError, match="a shard manifest lists .*shard-000000-000010.parquet"):
        split_files(tmp_path, "train")


def test_unilm_nav_tune_runs_from_the_command_line(tiny_qwen3_vl, affordance_records, tmp_path, capsys):
    out = tmp_path / "cli"
    argv = [
        "tune",
        "--data",
        affordance_records,
        "--model",
        tiny_qwen3_vl,
        "--out",
        str(out),
        "--preset",
        "lora-tiny",
        "--max-steps",
        "2",
        "--lora-r",
        "4",
        "--no-progress",
        "--eval-records",
        "1",
    ]
    assert main(argv) == 0
    assert "tune: step 2/2" in capsys.readouterr().out
    assert json.loads((out / "config.json").read_text())["adapter"]["r"] == 4
    assert (Path(out) / "adapter" / "adapter_model.safetensors").exists()
    capsys.readouterr()
    assert main(argv) == 2  # a TuneError is a UserError: one line, exit status 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"unilm-nav tune: {out} already holds checkpoints; pass --resume to continue or choose another --out"
    ]
    assert main(["tune", "--list-presets"]) == 0
    assert "lora-robobrain25-4b" in capsys.readouterr().out


def test_the_pointer_flags_left_tune_for_lab_and_no_preset_carries_an_auxiliary_loss(capsys):
    """``--pointer-weight`` / ``--pointer-target`` moved with the pointer loss to ``lab/pointer_loss.py``:
    ``unilm-nav tune`` refuses them as unknown options, and every preset trains the answers alone."""
    for flag in ("--pointer-target=region", "--pointer-weight=1"):
        with pytest.raises(SystemExit):
            build_parser().parse_args(["tune", "--data", "d", "--out", "o", flag])
        assert f"unrecognized arguments: {flag}" in capsys.readouterr().err
    assert all(preset.aux_losses == () for preset in PRESETS.values())


def test_base_pose_label_option_reaches_the_data_config_and_a_typo_is_an_argparse_error():
    args = build_parser().parse_args(["tune", "--data", "d", "--out", "o", "--base-pose-label", "nearest"])
    assert resolve_config("lora-default", overrides_from_args(args)).data.base_pose_label == "nearest"
    assert (
        resolve_config(
            "lora-default",
            overrides_from_args(build_parser().parse_args(["tune", "--data", "d", "--out", "o"])),
        ).data.base_pose_label
        == "labelled"
    )
    with pytest.raises(SystemExit):
        build_parser().parse_args(["tune", "--data", "d", "--out", "o", "--base-pose-label", "closest"])


def test_language_layers_option_parses_lists_and_negatives_and_a_word_is_an_argparse_error(capsys):
    def layers(*extra):
        args = build_parser().parse_args(["tune", "--data", "d", "--out", "o", *extra])
        return resolve_config("scratch-tiny", overrides_from_args(args)).adapter.language_layers

    assert layers() is None
    assert layers("--language-layers", "-1") == (-1,)
    assert layers("--language-layers", "2,3") == (2, 3)
    args = build_parser().parse_args(
        ["tune", "--data", "d", "--out", "o", "--freeze", r"layers\.2\.self_attn"]
    )
    assert resolve_config("scratch-tiny", overrides_from_args(args)).adapter.freeze == r"layers\.2\.self_attn"
    with pytest.raises(SystemExit):
        layers("--language-layers", "top")
    assert "comma-separated layer indices" in capsys.readouterr().err


@given(st.lists(st.integers(-12, 11), min_size=1, max_size=6), st.integers(1, 12))
def test_resolved_layers_are_the_sorted_distinct_indices_or_a_named_refusal(layers, count):
    config = AdapterConfig(language_layers=tuple(layers))
    if all(-count <= i < count for i in layers):
        resolved = config.resolved_layers(count)
        assert resolved == tuple(sorted({i % count for i in layers}))
        assert all(0 <= i < count for i in resolved)
    else:
        with pytest.raises(ValueError, match="does not exist in a language model of"):
            config.resolved_layers(count)

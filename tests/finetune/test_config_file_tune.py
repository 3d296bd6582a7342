"""``unilm-nav tune --config FILE.yaml``: a file runs the tiny checkpoint to the same config and the
same losses as the equivalent flags, a flag or dotted override beats the file, ``--print-config``
reads back to itself, bad files are one line and exit 2 from the real console script, and a fuzzed
file is either a valid ``TuneConfig`` or such an error (docs/config.md)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from unilm_nav.engine.cli import main
from unilm_nav.engine.config_files import (
    ConfigValues,
    build_config,
    config_values,
    config_yaml,
    read_config_file,
)
from unilm_nav.finetune.cli import tune_schema
from unilm_nav.finetune.config import TuneConfig
from unilm_nav.finetune.presets import get_preset

from unilm_nav.errors import UserError

SMALL = {"loop": {"max_steps": 2, "batch_size": 1, "eval_records": 0}, "data": {"val_split": "none"}}


def _print_config(argv: list[str], capsys) -> str:
    assert main(["tune", *argv, "--print-config"]) == 0
    return capsys.readouterr().out


def _yaml(path, values: dict) -> str:
    path.write_text(yaml.safe_dump(values, sort_keys=False))
    return str(path)


def test_a_yaml_config_runs_tune_to_the_same_config_and_losses_as_the_flags(
    tiny_qwen3_vl, affordance_records, tmp_path, capsys
):
    flags = ["--data", affordance_records, "--model", tiny_qwen3_vl, "--preset", "lora-tiny", "--lora-r", "4"]
    flags += [
        "--max-steps",
        "2",
        "--batch-size",
        "1",
        "--eval-records",
        "0",
        "--val-split",
        "none",
        "--no-progress",
    ]
    assert main(["tune", *flags, "--out", str(tmp_path / "flags")]) == 0
    values = {
        "model": tiny_qwen3_vl,
        "data_dir": affordance_records,
        "preset": "lora-tiny",
        "adapter": {"r": 4},
    }
    values.update({**SMALL, "loop": {**SMALL["loop"], "progress": False}})
    config = _yaml(tmp_path / "tune.yaml", values)
    assert main(["tune", "--config", config, "--out", str(tmp_path / "file")]) == 0
    capsys.readouterr()
    saved = {name: json.loads((tmp_path / name / "config.json").read_text()) for name in ("flags", "file")}
    assert saved["flags"].pop("out") != saved["file"].pop("out")
    assert saved["flags"] == saved["file"]
    losses = {
        name: json.loads((tmp_path / name / "summary.json").read_text())["final_train_loss"]
        for name in ("flags", "file")
    }
    assert losses["flags"] == losses["file"] and losses["flags"] is not None
    # each run folder holds its resolved config as YAML, which reads back to the run's config
    for name in ("flags", "file"):
        written = tmp_path / name / "config.yaml"
        found = ConfigValues()
        for key, value in read_config_file(tune_schema(), written).items():
            found.set(key, value, str(written))
        again = build_config(tune_schema(), found, base=get_preset("lora-tiny"))
        assert again == TuneConfig.from_dict(json.loads((tmp_path / name / "config.json").read_text()))


def test_flags_and_dotted_overrides_beat_the_file_and_print_config_reads_back_to_itself(tmp_path, capsys):
    config = _yaml(tmp_path / "t.yaml", {"model": "m", "preset": "lora-tiny", "adapter": {"r": 4}, **SMALL})
    plain = yaml.safe_load(_print_config(["--config", config], capsys))
    assert (plain["adapter"]["r"], plain["loop"]["max_steps"], plain["preset"]) == (4, 2, "lora-tiny")
    dotted = yaml.safe_load(
        _print_config(["--config", config, "--adapter.r", "2", "--loop.max_steps=3"], capsys)
    )
    assert (dotted["adapter"]["r"], dotted["loop"]["max_steps"]) == (2, 3)
    flagged = yaml.safe_load(
        _print_config(["--config", config, "--lora-r", "8", "--preset", "full-tiny"], capsys)
    )
    assert (flagged["adapter"]["r"], flagged["preset"], flagged["adapter"]["method"]) == (
        8,
        "full-tiny",
        "full",
    )
    assert flagged["loop"]["max_steps"] == 2  # the file's value over the flag's preset
    printed = _print_config(["--config", config, "--adapter.alpha", "3", "--data", "d", "--out", "o"], capsys)
    again = tmp_path / "printed.yaml"
    again.write_text(printed)
    assert _print_config(["--config", str(again)], capsys) == printed
    assert main(["tune", "--config", config, "--adapter.r", "2", "--lora-r", "3", "--print-config"]) == 2
    assert "--lora-r 3 and --adapter.r 2 both set adapter.r; give one" in capsys.readouterr().err
    # the preset chosen by the model's size is said on stderr: stdout stays the YAML alone
    assert main(["tune", "--model", "unilm-nav-tiny", "--print-config"]) == 0
    chosen = capsys.readouterr()
    assert yaml.safe_load(chosen.out)["preset"] == "lora-default" and "preset lora-default" in chosen.err


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    env.pop("UNILM_NAV_DEBUG", None)
    return subprocess.run(
        [sys.executable, "-m", "unilm_nav.engine.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


@pytest.mark.parametrize(
    ("text", "named"),
    [
        (
            "preset: lora-tiny\nadapter:\n  rank: 4\n",
            ("unknown key 'adapter.rank'", "did you mean 'adapter.r'"),
        ),
        ("preset: lora-tiny\nlora_r: 4\n", ("unknown key 'lora_r'", "'adapter.r' (the key of --lora-r)")),
        ("preset: lora-tiny\nadapter:\n  r: four\n", ("adapter.r: expected int, got 'four'",)),
        ("preset: lora-tiny\nadapter:\n  r: 0\n", ("AdapterConfig.r must be at least 1", ": adapter.r)")),
        ("preset: lora-tinyy\n", ("preset: unknown tuning preset 'lora-tinyy'", "did you mean 'lora-tiny'")),
        ("out: !!python/object/apply:os.system ['touch MARKER']\n", ("line 1: the tag", "is refused")),
    ],
)
def test_a_bad_config_file_is_one_line_and_exit_2_from_the_console_script(tmp_path, text, named):
    marker = tmp_path / "MARKER"
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace("MARKER", str(marker)))
    done = _cli("tune", "--config", str(path), "--print-config")
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert lines[0].startswith("unilm-nav tune: ") and (str(path) in lines[0]), lines[0]
    for part in named:
        assert part in lines[0], (part, lines[0])
    assert not marker.exists(), "nothing in a config file runs"
    assert done.stdout == ""


def test_a_missing_config_file_is_one_line_and_exit_2(tmp_path):
    done = _cli("tune", "--config", str(tmp_path / "missing.yaml"), "--data", "d", "--out", "o")
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip() == f"unilm-nav tune: --config {tmp_path / 'missing.yaml'}: does not exist"


def test_tune_help_lists_the_keys_with_their_docs():
    done = _cli("tune", "--help")
    assert done.returncode == 0
    for text in ("--config FILE.yaml", "--print-config", "--adapter.r INT", "(flag: --lora-r)"):
        assert text in done.stdout, text
    assert "repeat factors per epoch" in " ".join(done.stdout.split())  # DataConfig's docstring


# --- fuzzing: any file is a valid TuneConfig or one line naming the file ------------------------------

_SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**40), 2**40),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)
_VALUES = st.recursive(_SCALARS, lambda inner: st.lists(inner, max_size=3), max_leaves=6)
_KEYS = st.one_of(
    st.sampled_from(sorted(tune_schema().leaves)),
    st.sampled_from(["adapter", "loop", "lora_r"]),
    st.text(max_size=6),
)


def _nested(flat: dict) -> dict:
    out: dict = {}
    for key, value in flat.items():
        *sections, name = str(key).split(".")
        inner = out
        for section in sections:
            inner = inner.setdefault(section, {}) if isinstance(inner.get(section, {}), dict) else {}
        inner[name] = value
    return out


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.dictionaries(_KEYS, _VALUES, max_size=5))
def test_a_fuzzed_config_file_is_a_valid_config_or_one_line_naming_the_file(tmp_path, flat):
    path = tmp_path / "fuzz.yaml"
    path.write_text(yaml.safe_dump(_nested(flat)))
    try:
        found = ConfigValues()
        for key, value in read_config_file(tune_schema(), path).items():
            found.set(key, value, str(path))
        config = build_config(tune_schema(), found, base=get_preset("lora-tiny"))
    except UserError as error:
        message = str(error)
        assert "\n" not in message and (str(path) in message), message
    else:
        assert isinstance(config, TuneConfig)
        for key, value in found.values.items():
            got = config
            for name in key.split("."):
                got = getattr(got, name)
            assert got == value or (got != got and value != value), key  # NaN: the same NaN


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    preset=st.sampled_from(["lora-tiny", "full-tiny", "lora-default"]),
    r=st.integers(1, 512),
    lr=st.floats(1e-9, 10.0),
    layers=st.none() | st.lists(st.integers(-8, 8), min_size=1, max_size=3).map(tuple),
    weights=st.lists(
        st.tuples(st.sampled_from(["affordance", "base_pose"]), st.floats(0, 4)), max_size=2
    ).map(tuple),
)
def test_a_valid_config_written_as_yaml_reads_back_to_itself(tmp_path, preset, r, lr, layers, weights):
    base = get_preset(preset)
    config = dataclasses.replace(
        base,
        adapter=dataclasses.replace(base.adapter, r=r, language_layers=layers),
        optim=dataclasses.replace(base.optim, lr=lr),
        data=dataclasses.replace(base.data, stage_weights=weights),
    )
    path = tmp_path / "round.yaml"
    path.write_text(config_yaml(tune_schema(), config))
    found = config_values(tune_schema(), argparse.Namespace(config=[str(path)]))
    assert build_config(tune_schema(), found, base=get_preset(found.values["preset"])) == config

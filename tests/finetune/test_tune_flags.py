"""``tune``'s numeric flags are refused while parsing (one line, exit 2), and the same fields in the
config dataclasses refuse the Python API and a hand-edited ``config.json``."""

from __future__ import annotations

import argparse
import json
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st
from unilm_nav.engine.cli import main
from unilm_nav.engine.cli_types import (
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
    unit_interval_float,
)
from unilm_nav.finetune.config import LoopConfig, TuneConfig
from unilm_nav.finetune.presets import resolve_config
from unilm_nav.finetune.train import TuneError, run

BASE = ["tune", "--data", "d", "--out", "o", "--preset", "lora-tiny"]


@pytest.mark.parametrize(
    ("flag", "value", "message"),
    [
        ("--batch-size", "0", "must be 1 or more, got '0'"),  # was a ZeroDivisionError
        ("--grad-accum", "0", "must be 1 or more, got '0'"),  # was a ZeroDivisionError
        ("--max-steps", "-1", "must be 1 or more, got '-1'"),  # was an untrained export with exit 0
        ("--max-steps", "0", "must be 1 or more, got '0'"),  # was the epochs' 180 steps
        ("--stop-after-steps", "0", "must be 1 or more"),
        ("--eval-every", "-1", "must be 0 or more, got '-1'"),
        ("--save-every", "-5", "must be 0 or more"),
        ("--lr", "0", "must be above 0, got '0'"),
        ("--lr", "-0.0001", "must be above 0"),
        ("--lr", "nan", "expected a finite number, got 'nan'"),
        ("--epochs", "0", "must be above 0"),
        ("--epochs", "inf", "expected a finite number"),
        ("--lora-r", "0", "must be 1 or more"),
        ("--lora-alpha", "-2", "must be above 0"),
        ("--lora-dropout", "1", "must be at least 0 and below 1, got '1'"),
        ("--warmup-steps", "-1", "must be 0 or more"),
        ("--seed", "-3", "must be 0 or more"),
        ("--eval-records", "-1", "must be 0 or more"),
        ("--max-records", "0", "must be 1 or more"),
        ("--num-workers", "-1", "must be 0 or more"),
        ("--memory-budget-gb", "-1", "must be 0 or more"),
        ("--batch-size", "two", "expected a whole number, got 'two'"),
        ("--batch-size", "2.5", "expected a whole number, got '2.5'"),
        ("--lr", "fast", "expected a number, got 'fast'"),
    ],
)
def test_a_bad_numeric_flag_is_one_error_line_and_exit_2(flag, value, message, capsys):
    with pytest.raises(SystemExit) as stopped:
        main(BASE + [flag, value])
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"unilm-nav tune: error: argument {flag}: {message}") and last.endswith(
        f"{value!r}"
    )
    assert "Traceback" not in err


def test_the_limits_themselves_are_accepted():
    from unilm_nav.engine.cli import build_parser
    from unilm_nav.finetune.cli import overrides_from_args

    args = build_parser().parse_args(
        BASE
        + [
            "--batch-size",
            "1",
            "--grad-accum",
            "1",
            "--max-steps",
            "1",
            "--save-every",
            "0",
            "--eval-every",
            "0",
            "--warmup-steps",
            "0",
            "--seed",
            "0",
            "--lora-dropout",
            "0",
            "--memory-budget-gb",
            "0",
            "--lr",
            "1e-9",
        ]
    )
    config = resolve_config(args.preset, overrides_from_args(args))
    assert (config.loop.batch_size, config.loop.max_steps, config.loop.save_every, config.optim.lr) == (
        1,
        1,
        0,
        1e-9,
    )


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("loop.batch_size", 0, "LoopConfig.batch_size must be at least 1, got 0"),
        ("loop.grad_accum", 0, "LoopConfig.grad_accum must be at least 1, got 0"),
        ("loop.max_steps", -1, "LoopConfig.max_steps must be at least 1, got -1"),
        ("loop.max_steps", 0, "LoopConfig.max_steps must be at least 1, got 0"),
        ("loop.save_every", -1, "LoopConfig.save_every must be at least 0, got -1"),
        ("loop.eval_every", -1, "LoopConfig.eval_every must be at least 0, got -1"),
        ("loop.epochs", float("nan"), "LoopConfig.epochs must be a finite number, got nan"),
        ("loop.seed", 2**32, "LoopConfig.seed must be below 4.29497e+09, got 4294967296"),
        ("loop.batch_size", True, "LoopConfig.batch_size must be a whole number, got True"),
        ("loop.grad_accum", 2.0, "LoopConfig.grad_accum must be a whole number, got 2.0"),
        ("loop.keep_checkpoints", 0, "LoopConfig.keep_checkpoints must be at least 1"),
        ("optim.lr", 0.0, "OptimConfig.lr must be above 0, got 0.0"),
        ("optim.lr", -1e-4, "OptimConfig.lr must be above 0"),
        ("optim.warmup_steps", -1, "OptimConfig.warmup_steps must be at least 0"),
        ("optim.betas", (0.9, 1.0), "OptimConfig.betas must be below 1, got 1.0"),
        ("optim.max_grad_norm", float("inf"), "OptimConfig.max_grad_norm must be a finite number"),
        ("adapter.r", 0, "AdapterConfig.r must be at least 1, got 0"),
        ("adapter.dropout", 1.0, "AdapterConfig.dropout must be below 1, got 1.0"),
        ("data.max_records", 0, "DataConfig.max_records must be at least 1, got 0"),
        ("data.num_workers", -1, "DataConfig.num_workers must be at least 0"),
    ],
)
def test_the_config_dataclasses_refuse_the_same_values(field, value, message):
    with pytest.raises(ValueError, match="^" + re.escape(message)):
        resolve_config("lora-tiny", {field: value})


def test_a_hand_edited_config_json_with_batch_size_0_is_refused_on_resume(tmp_path):
    """``TuneConfig.from_dict`` builds the dataclasses, so a saved config that was edited is refused too."""
    saved = json.loads(resolve_config("lora-tiny", {"model": "m"}).to_json())
    saved["loop"]["batch_size"] = 0
    with pytest.raises(ValueError, match="LoopConfig.batch_size must be at least 1, got 0"):
        TuneConfig.from_dict(saved)


def test_the_python_api_refuses_before_anything_is_written(tiny_qwen3_vl, tmp_path):
    with pytest.raises(ValueError, match="LoopConfig.max_steps must be at least 1, got -1"):
        LoopConfig(max_steps=-1)
    with pytest.raises(TuneError, match="TuneConfig.out is empty; pass --out"):
        run(resolve_config("lora-tiny", {"model": tiny_qwen3_vl, "data_dir": str(tmp_path)}))


def test_a_bad_preset_field_from_the_command_line_is_one_line_and_exit_2(capsys):
    assert main(BASE + ["--preset", "lora-tinyy"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("unilm-nav tune: ") and "lora-tiny" in err[0]
    assert main(["tune", "--out", "o"]) == 2
    assert capsys.readouterr().err.strip() == "unilm-nav tune: --data required (or --list-presets)"


@given(st.integers(-(10**6), 10**6))
def test_the_integer_types_hold_their_bounds(value):
    for parse, minimum in ((positive_int, 1), (non_negative_int, 0)):
        if value >= minimum:
            assert parse(str(value)) == value
        else:
            with pytest.raises(argparse.ArgumentTypeError):
                parse(str(value))


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_the_float_types_hold_their_bounds_and_refuse_nan_and_infinity(value):
    import math

    for parse, holds in (
        (positive_float, lambda v: v > 0),
        (non_negative_float, lambda v: v >= 0),
        (unit_interval_float, lambda v: 0 <= v < 1),
    ):
        if math.isfinite(value) and holds(value):
            assert parse(repr(value)) == value
        else:
            with pytest.raises(argparse.ArgumentTypeError):
                parse(repr(value))

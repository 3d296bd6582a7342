"""What a run leaves for its user, on real tiny runs: ``summary.json`` agreeing with the run's own log,
the loss plot, a filled adapter card, ``tune merge``'s own card and metadata (not the base's), and
``--report-to tensorboard`` event files (or one line when the tracker's package is missing)."""

from __future__ import annotations

import hashlib
import importlib.util
import json
from pathlib import Path

import pytest
from unilm_nav.checkpoints.resolve import resolve_checkpoint
from unilm_nav.engine.cli import main
from unilm_nav.finetune.presets import resolve_config
from unilm_nav.finetune.run_summary import ema, smoothing_weight
from unilm_nav.finetune.train import run

STEPS = 12


@pytest.fixture(scope="module")
def lora_run(tiny_qwen3_vl, affordance_records, tmp_path_factory):
    out = tmp_path_factory.mktemp("outputs") / "lora"
    cfg = resolve_config(
        "lora-tiny",
        {
            "model": tiny_qwen3_vl,
            "data_dir": affordance_records,
            "out": str(out),
            "loop.max_steps": STEPS,
            "loop.eval_every": 4,
            "loop.eval_records": 1,
            "loop.log_every": 1,
            "loop.progress": False,
            "loop.report_to": "tensorboard" if importlib.util.find_spec("tensorboard") else "none",
        },
    )
    return run(cfg)


def _metrics(out) -> list[dict]:
    return [json.loads(line) for line in (Path(out) / "metrics.jsonl").read_text().splitlines()]


def test_summary_agrees_with_the_runs_own_log(lora_run):
    summary = json.loads((Path(lora_run.out) / "summary.json").read_text())
    logged = _metrics(lora_run.out)
    train = [m for m in logged if "loss" in m]
    evals = [m for m in logged if "eval_loss" in m]
    assert summary["steps"] == summary["total_steps"] == STEPS == train[-1]["step"] and summary["finished"]
    assert summary["final_train_loss"] == train[-1]["loss"]
    weight = smoothing_weight(STEPS)
    assert summary["final_train_loss_smoothed"] == pytest.approx(ema([m["loss"] for m in train], weight)[-1])
    assert f"weight {weight:.3g}" in summary["smoothing"]
    assert [m["step"] for m in evals] == [4, 8, 12] and summary["evaluations"] == 3
    best = min(evals, key=lambda m: m["eval_loss"])
    assert (summary["best_eval_loss"], summary["best_eval_step"]) == (best["eval_loss"], best["step"])
    assert (summary["final_eval_loss"], summary["final_eval_step"]) == (evals[-1]["eval_loss"], 12)
    assert summary["samples"] == summary["session_samples"] > 0
    assert summary["samples_per_s"] == pytest.approx(summary["session_samples"] / summary["train_loop_s"])
    assert summary["wall_time_s"] >= summary["train_loop_s"] > train[-1]["elapsed_s"] * 0.99
    assert summary["preset"] == "lora-tiny" and summary["export_dir"] == lora_run.export_dir
    assert summary["val"] == "2 val records from split 'val'"
    assert lora_run.summary.best_eval_loss == best["eval_loss"]


def test_the_loss_plot_is_written(lora_run):
    png = (Path(lora_run.out) / "loss_curve.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_the_adapter_card_is_filled_from_the_run(lora_run, tiny_qwen3_vl, affordance_records):
    adapter = Path(lora_run.export_dir)
    card = (adapter / "README.md").read_text()
    assert "More Information Needed" not in card, "peft's template is replaced"
    summary = lora_run.summary
    digest = hashlib.sha256((adapter / "data_manifest.json").read_bytes()).hexdigest()
    for expected in (
        f'base_model: "{tiny_qwen3_vl}"',
        f"| base model | `{tiny_qwen3_vl}` |",
        "| preset | `lora-tiny` |",
        f"{STEPS} optimizer steps of {STEPS}",
        f"best {summary.best_eval_loss:.4f} at step {summary.best_eval_step}",
        f"`{Path(affordance_records).resolve()}`",
        "4 (affordance 4)",
        digest,
        f"unilm-nav run --model {tiny_qwen3_vl} --adapter {adapter}",
        "LoRA r 32, alpha 64",
    ):
        assert expected in card, expected
    record = json.loads((adapter / "tune_config.json").read_text())
    assert record["evaluation"]["best_eval_loss"] == summary.best_eval_loss and record["total_steps"] == STEPS


def test_merge_writes_its_own_card_and_metadata_and_says_what_it_wrote(lora_run, tmp_path, capsys):
    adapter, merged = Path(lora_run.export_dir), tmp_path / "merged"
    assert main(["tune", "merge", str(adapter), "--out", str(merged)]) == 0
    base = resolve_checkpoint(json.loads((adapter / "tune_config.json").read_text())["base_checkpoint"])
    assert f"tune merge: wrote {merged} (base {base.path} + adapter {adapter}" in capsys.readouterr().out
    card = (merged / "README.md").read_text()
    assert "# merged (unilm-nav tune merge)" in card and f"| adapter | `{adapter}`, merged" in card
    assert f"{STEPS} optimizer steps" in card and "library_name: transformers" in card
    metadata = json.loads((merged / "unilm_nav.json").read_text())
    assert metadata["tuned_from"]["method"] == "lora-merged" and metadata["tuned_from"]["step"] == STEPS
    assert "registry_name" not in metadata and "recommended" not in metadata
    again = resolve_checkpoint(str(merged))
    assert (again.grammar, again.min_pixels, again.max_pixels) == (
        base.grammar,
        base.min_pixels,
        base.max_pixels,
    )
    assert main(["tune", "merge", str(adapter), "--out", str(base.path)]) == 2
    assert "is the base model folder; merge into a new folder" in capsys.readouterr().err


def test_a_merge_of_the_embedded_model_is_not_the_embedded_model(affordance_records, tmp_path, capsys):
    """The issue's case: the merge copied unilm-nav-tiny's card, registry name and recommended preset."""
    cfg = resolve_config(
        "lora-tiny",
        {
            "model": "unilm-nav-tiny",
            "data_dir": affordance_records,
            "out": str(tmp_path / "run"),
            "loop.max_steps": 1,
            "loop.eval_records": 0,
            "loop.progress": False,
        },
    )
    adapter = run(cfg).export_dir
    merged = tmp_path / "unilm-nav-tiny"  # even a folder of the same name is not the registry entry
    assert main(["tune", "merge", adapter, "--out", str(merged)]) == 0
    embedded = resolve_checkpoint("unilm-nav-tiny")
    metadata = json.loads((merged / "unilm_nav.json").read_text())
    assert "registry_name" not in metadata and "recommended" not in metadata and "recipe" not in metadata
    assert metadata["tuned_from"]["base_registry_name"] == "unilm-nav-tiny"
    assert metadata["pointer_head"] == {"layer": -2, "head": 0}, "the base's pointer head is kept"
    card = (merged / "README.md").read_text()
    assert card != (embedded.path / "README.md").read_text() and "`unilm-nav-tiny`" in card
    again = resolve_checkpoint(str(merged))
    assert again.entry is None and again.max_pixels == embedded.max_pixels == 224 * 320


@pytest.mark.skipif(importlib.util.find_spec("tensorboard") is None, reason="tensorboard not installed")
def test_report_to_tensorboard_writes_the_logged_values(lora_run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    folder = Path(lora_run.out) / "tensorboard"
    assert list(folder.glob("events.out.tfevents.*"))
    events = EventAccumulator(str(folder))
    events.Reload()
    logged = _metrics(lora_run.out)
    losses = [(e.step, e.value) for e in events.Scalars("train/loss")]
    assert losses == [(m["step"], pytest.approx(m["loss"])) for m in logged if "loss" in m]
    assert [e.step for e in events.Scalars("eval/eval_loss")] == [4, 8, 12]


def test_a_tracker_that_is_not_installed_is_one_line_and_exit_2(
    tiny_qwen3_vl, affordance_records, tmp_path, capsys
):
    missing = "wandb" if importlib.util.find_spec("wandb") is None else None
    if missing is None:
        pytest.skip("wandb is installed here")
    out = tmp_path / "wandb"
    argv = ["tune", "--model", tiny_qwen3_vl, "--data", affordance_records, "--out", str(out), "--preset",
            "lora-tiny", "--max-steps", "1", "--report-to", "wandb"]  # fmt: skip
    assert main(argv) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "unilm-nav tune: --report-to wandb needs the wandb package, which is not installed: pip install wandb"
    ]
    assert not out.exists(), "refused before anything loads or is written"

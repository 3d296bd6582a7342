"""A val split that is missing or empty is carved from train's scenes and said, never skipped silently;
one scene is refused with the ways on; ``--val-split none`` turns evaluation off, said too."""

from __future__ import annotations

import json
from pathlib import Path

import datasets
import pytest
from unilm_nav.data_gen.records import DataError
from unilm_nav.engine.cli import main
from unilm_nav.finetune.val_split import hold_out_scenes, scene_keys


def _records(scenes: list[int], per_scene: int) -> datasets.Dataset:
    rows = [(s, r) for s in scenes for r in range(per_scene)]
    return datasets.Dataset.from_dict(
        {
            "scene_family": ["kitchen"] * len(rows),
            "scene_seed": [0] * len(rows),
            "scene_index": [s for s, _ in rows],
            "stage": [f"stage-{r}" for _, r in rows],
        }
    )


@pytest.mark.parametrize(("scenes", "held"), [(2, 1), (4, 1), (12, 1), (20, 2), (45, 4)])
def test_whole_scenes_are_held_out_about_a_tenth_and_always_the_same(scenes, held):
    train = _records(list(range(scenes)), per_scene=3)
    kept, val, note = hold_out_scenes(train, "DATA", "val", "train")
    assert (note.scenes, note.records, note.of_scenes, note.of_records) == (
        held,
        3 * held,
        scenes,
        3 * scenes,
    )
    assert len(kept) + len(val) == len(train) and len(val) == 3 * held
    assert not set(scene_keys(kept)) & set(scene_keys(val)), "no scene on both sides"
    assert (
        f"holding out {3 * held} of {3 * scenes} 'train' records ({held} of {scenes} scenes)"
        in note.describe()
    )
    again = hold_out_scenes(train, "DATA", "val", "train")[1]
    assert scene_keys(again) == scene_keys(val), "deterministic: a resume sees the same split"


def test_a_single_scene_is_refused_with_the_ways_on():
    with pytest.raises(DataError) as refused:
        hold_out_scenes(_records([7], per_scene=5), "data/s0", "val", "train")
    message = str(refused.value)
    assert message.startswith("data/s0: split 'val' has no records") and "--val-split none" in message
    assert "--scenes" in message and "--val-split SPLIT" in message


@pytest.fixture(scope="module")
def no_val_records(tmp_path_factory) -> str:
    from unilm_nav.finetune.synthetic import SyntheticConfig, write_synthetic_records

    return str(
        write_synthetic_records(
            tmp_path_factory.mktemp("records") / "no-val", SyntheticConfig(train=10, val=0, seed=4)
        )
    )


def _tune(model, data, out, *extra):
    return ["tune", "--model", model, "--data", data, "--out", str(out), "--preset", "lora-tiny", "--max-steps",
            "2", "--eval-records", "0", "--no-progress", *extra]  # fmt: skip


def test_a_run_without_val_records_evaluates_on_held_out_scenes(
    tiny_qwen3_vl, no_val_records, tmp_path, capsys
):
    out = tmp_path / "carved"
    assert main(_tune(tiny_qwen3_vl, no_val_records, out)) == 0
    printed = capsys.readouterr().out
    assert (
        "val: split 'val' has no records: holding out 1 of 10 'train' records (1 of 10 scenes) as val"
        in printed
    )
    assert "9 train records" in printed
    evals = [m for m in map(json.loads, (out / "metrics.jsonl").read_text().splitlines()) if "eval_loss" in m]
    assert evals and evals[-1]["eval_loss"] > 0
    manifest = json.loads((out / "data_manifest.json").read_text())
    assert manifest["val_held_out"]["records"] == 1 and manifest["splits"]["train"]["records"] == 9
    assert len(manifest["val_held_out"]["scenes_held_out"]) == 1
    assert "holding out 1 of 10" in json.loads((out / "summary.json").read_text())["val"]


def test_val_split_none_trains_without_evaluation_and_says_so(
    tiny_qwen3_vl, no_val_records, tmp_path, capsys
):
    out = tmp_path / "none"
    assert main(_tune(tiny_qwen3_vl, no_val_records, out, "--val-split", "none")) == 0
    printed = capsys.readouterr().out
    assert "val: no evaluation (--val-split none)" in printed and "10 train records" in printed
    metrics = out / "metrics.jsonl"  # 2 steps, logged every 10: only an evaluation would write it
    assert not metrics.exists() or "eval_loss" not in metrics.read_text()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["best_eval_loss"] is None and summary["evaluations"] == 0
    assert "no val loss (no evaluation (--val-split none))" in printed
    assert "not evaluated" in (Path(out) / "adapter" / "README.md").read_text()

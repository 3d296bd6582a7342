"""``--base-pose-label nearest``: the taught pose is the feasible one on the label's ring nearest the
robot, checked on real data_gen records (MuJoCo scenes) and through the real sample encoder."""

from __future__ import annotations

import math

import pytest
from unilm_nav.engine.formats import get_format
from unilm_nav.finetune.config import DataConfig
from unilm_nav.finetune.pose_labels import nearest_feasible_pose, relabel_base_pose
from unilm_nav.finetune.samples import RecordText, SampleEncoder, record_text

pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def base_pose_rows(scene_records):
    from unilm_nav.finetune.data import load_split

    rows = [
        row
        for split in ("train", "val", "test")
        for row in load_split(scene_records, split, required=False) or []
        if row["stage"] == "base_pose"
    ]
    assert rows, "the generated scenes hold no base-pose records"
    return rows


def _ring(label, pose) -> float:
    return math.dist(label["target_base"][:2], pose[:2])


def test_nearest_is_a_reachable_pose_on_the_labels_ring_and_none_is_nearer(base_pose_rows):
    fmt = get_format("base-pose")
    for row in base_pose_rows:
        record = record_text(row)
        label = record.label
        new = relabel_base_pose(record, "nearest")
        before, after = fmt.parse(record.answer), fmt.parse(new.answer)
        assert (after.arm_reach, after.arm_lift) == (before.arm_reach, before.arm_lift)
        poses, reachable = label["feasible"]["poses_local"], label["feasible"]["reachable"]
        chosen = (after.x, after.y, after.theta)
        assert any(ok and math.dist(chosen, p) < 1e-3 for p, ok in zip(poses, reachable)), (
            "not a reachable feasible pose"
        )
        ring = _ring(label, label["pose_local"])
        assert abs(_ring(label, chosen) - ring) <= 0.011
        nearest = min(
            math.hypot(p[0], p[1])
            for p, ok in zip(poses, reachable)
            if ok and abs(_ring(label, p) - ring) <= 0.01
        )
        assert math.hypot(after.x, after.y) == pytest.approx(nearest, abs=1e-3)
        assert math.hypot(after.x, after.y) <= math.hypot(before.x, before.y) + 1e-3
        assert relabel_base_pose(record, "labelled") is record


def test_other_stages_and_records_without_a_feasible_set_are_left_alone(base_pose_rows):
    record = record_text(base_pose_rows[0])
    bare = RecordText(
        stage="base_pose", prompt=record.prompt, answer=record.answer, images=record.images, label={}
    )
    assert relabel_base_pose(bare, "nearest") is bare
    assert nearest_feasible_pose({"feasible": {"poses_local": []}}) is None
    other = RecordText(
        stage="affordance", prompt="p", answer='[{"point_2d": [1, 2]}]', images=(), label=record.label
    )
    assert relabel_base_pose(other, "nearest") is other
    with pytest.raises(ValueError, match="base pose label"):
        relabel_base_pose(record, "closest")
    with pytest.raises(ValueError, match="DataConfig.base_pose_label"):
        DataConfig(base_pose_label="closest")


def test_the_encoder_teaches_the_relabelled_answer(base_pose_rows, qwen3_view):
    record = record_text(base_pose_rows[0])
    taught = SampleEncoder(qwen3_view, base_pose_label="nearest").encode(record)
    answer = relabel_base_pose(record, "nearest").answer
    target = taught["input_ids"][taught["labels"] >= 0]
    assert qwen3_view.tokenizer.decode(target.tolist()).startswith(answer)
    with pytest.raises(ValueError, match="base_pose_label"):
        SampleEncoder(qwen3_view, base_pose_label="closest")


def test_a_tuning_runs_data_relabels_through_its_data_config(scene_records, qwen3_view):
    """``DataConfig.base_pose_label`` reaches the encoder that ``build_run_data`` gives the training loop."""
    from unilm_nav.finetune.config import LoopConfig
    from unilm_nav.finetune.data import load_split
    from unilm_nav.finetune.run_data import build_run_data

    split = next(s for s in ("train", "val", "test") if load_split(scene_records, s, required=False))
    data = build_run_data(
        scene_records,
        DataConfig(base_pose_label="nearest", train_split=split, val_split=split),
        LoopConfig(batch_size=2),
        qwen3_view,
    )
    assert data.train_samples.encoder.base_pose_label == "nearest"
    rows = [i for i in range(len(data.train)) if data.train[i]["stage"] == "base_pose"]
    assert rows, f"split {split!r} has no base-pose record"
    sample = data.train_samples[rows[0]]
    taught = qwen3_view.tokenizer.decode(sample["input_ids"][sample["labels"] >= 0].tolist())
    assert taught.startswith(relabel_base_pose(record_text(data.train[rows[0]]), "nearest").answer)

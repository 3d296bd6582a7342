"""Synthetic record sets: distractor squares never cover the target, whose label pixel keeps its colour."""

from __future__ import annotations

import json

import numpy as np
import pytest
from unilm_nav.finetune.data import load_split
from unilm_nav.finetune.samples import record_text
from unilm_nav.finetune.synthetic import SHAPES, SyntheticConfig, write_synthetic_records


def test_distractors_are_other_colours_and_leave_the_target_pixel_alone(tmp_path):
    cfg = SyntheticConfig(train=24, val=0, image_size=(160, 112), distractors=(2, 3), size_range=(0.05, 0.12))
    rows = load_split(write_synthetic_records(tmp_path / "d", cfg), "train")
    colours = {name: np.array(rgb) for name, rgb in SHAPES}
    extra = []
    for i in range(len(rows)):
        row = rows[i]
        image = record_text(row).images[0]
        u, v = (int(c) for c in json.loads(row["label"])["pixel"])
        target = next(name for name in colours if name in row["prompt"])
        assert (image[v, u] == colours[target]).all()
        painted = {tuple(c) for c in image.reshape(-1, 3).tolist()} & {
            tuple(c.tolist()) for c in colours.values()
        }
        extra.append(len(painted) - 1)
    assert max(extra) >= 1 and sum(extra) >= len(rows)  # distractors are drawn, in other colours


def test_default_records_are_unchanged_by_the_new_options(tmp_path):
    a = load_split(write_synthetic_records(tmp_path / "a", SyntheticConfig()), "train")
    b = load_split(write_synthetic_records(tmp_path / "b", SyntheticConfig(distractors=(0, 0))), "train")
    assert [a[i]["answer"] for i in range(len(a))] == [b[i]["answer"] for i in range(len(b))]


def test_scene_nouns_rename_the_target_and_keep_the_images_and_its_colour_word(tmp_path):
    from unilm_nav.finetune.synthetic import scene_nouns

    nouns = scene_nouns()
    assert "mug" in nouns and "cereal box" in nouns and len(set(nouns)) == len(nouns)
    cfg = SyntheticConfig(train=24, val=0, image_size=(160, 112), distractors=(1, 3), size_range=(0.05, 0.12))
    plain = load_split(write_synthetic_records(tmp_path / "a", cfg), "train")
    renamed = load_split(
        write_synthetic_records(tmp_path / "b", SyntheticConfig(**{**cfg.__dict__, "nouns": nouns})), "train"
    )
    used = set()
    for i in range(len(plain)):
        assert (record_text(plain[i]).images[0] == record_text(renamed[i]).images[0]).all()
        shape = next(name for name, _ in SHAPES if f"the {name} " in plain[i]["prompt"])
        colour = shape.split()[0]
        noun = renamed[i]["prompt"].split(f"pick up the {colour} ", 1)[1].split(" from the ")[0]
        assert noun in nouns
        used.add(noun)
    assert len(used) >= 8  # drawn per record, not one noun per colour


@pytest.mark.parametrize("robot", ["stretch", "b2z1"])
def test_arm_pose_rule_stands_where_the_arm_reaches_the_target_at_75_percent(tmp_path, robot):
    """ "arm" answers as data_gen labels a last-mile record: the target on the arm's line at 75 % of
    its maximum reach from the shoulder; "front" (the shipped models' data) keeps 75 % from the base
    centre, facing it with the front. The targets drawn are the same under both rules."""
    from unilm_nav.engine.geometry import world_to_base
    from unilm_nav.engine.geometry.frames import base_pose_to_matrix
    from unilm_nav.engine.robots import get_robot

    cfg = SyntheticConfig(train=12, val=0, stages=("base_pose",), robot=robot, image_size=(96, 64))
    front = load_split(write_synthetic_records(tmp_path / "front", cfg), "train")
    arm = load_split(
        write_synthetic_records(tmp_path / "arm", SyntheticConfig(**{**cfg.__dict__, "pose_rule": "arm"})),
        "train",
    )
    spec = get_robot(robot)
    for a, f in zip(arm, front):
        la, lf = json.loads(a["label"]), json.loads(f["label"])
        assert la["target_base"] == lf["target_base"]
        target = np.asarray(la["target_base"])
        x, y, theta = lf["pose"]
        assert np.hypot(target[0] - x, target[1] - y) == pytest.approx(0.75 * spec.arm.max_reach, abs=0.003)
        x, y, theta = la["pose"]
        in_base = world_to_base(base_pose_to_matrix(x, y, theta), target)
        assert spec.reach_of(in_base) == pytest.approx(0.75 * spec.arm.max_reach, abs=0.005)
        planar = in_base[:2] - np.asarray(spec.arm.shoulder[:2])
        along = planar @ np.asarray(spec.arm.direction[:2])
        assert along == pytest.approx(np.hypot(*planar), abs=0.005)  # on the arm's line, in front of it
        assert json.loads(a["answer"])["arm_reach"] == pytest.approx(0.75 * spec.arm.max_reach, abs=0.001)


def test_unknown_pose_rule_names_the_field(tmp_path):
    with pytest.raises(ValueError, match=r"SyntheticConfig.pose_rule must be one of \('front', 'arm'\)"):
        write_synthetic_records(
            tmp_path / "x", SyntheticConfig(train=3, val=0, stages=("base_pose",), pose_rule="side")
        )


def test_cli_writes_base_pose_records_for_the_robot_and_rule_it_is_given(tmp_path):
    from unilm_nav.engine.robots import get_robot
    from unilm_nav.finetune.synthetic import main

    assert (
        main(
            [
                "--out",
                str(tmp_path / "d"),
                "--train",
                "4",
                "--val",
                "0",
                "--stages",
                "base_pose",
                "--width",
                "96",
                "--height",
                "64",
                "--robot",
                "b2z1",
                "--pose-rule",
                "arm",
            ]
        )
        == 0
    )
    rows = load_split(str(tmp_path / "d"), "train")
    assert len(rows) == 4 and {row["robot"] for row in rows} == {"b2z1"}
    reach = 0.75 * get_robot("b2z1").arm.max_reach
    assert all(json.loads(row["answer"])["arm_reach"] == pytest.approx(reach, abs=0.001) for row in rows)
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path / "e"), "--pose-rule", "side"])

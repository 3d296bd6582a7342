"""The nav2 goal: the quaternion, the stamp, the PoseStamped layout checked against the message
definitions rosbags carries (CDR round trip), result.json's ``nav_goal`` and ``unilm-nav run --print ros``
on a real MuJoCo episode."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import yaml
from unilm_nav.engine.geometry.frames import rotation_to_quaternion_wxyz, rotation_z
from unilm_nav.engine.goal_message import NavGoal, Stamp, goal_from_pose, yaw_to_quaternion
from unilm_nav.engine.pipeline_result import PipelineResult

typesys = pytest.importorskip(
    "rosbags.typesys", reason="rosbags (the dev extra) carries the ROS message definitions"
)
from rosbags.interfaces import Nodetype

BASE_TYPES = {"float64": float, "int32": int, "uint32": int, "string": str}

YAWS = (0.0, 0.3, -1.2, math.pi / 2, -math.pi, 3.0, 2 * math.pi + 0.5)


@pytest.mark.parametrize("yaw", YAWS)
def test_the_quaternion_is_the_rotation_about_z(yaw):
    qx, qy, qz, qw = yaw_to_quaternion(yaw)
    w, x, y, z = rotation_to_quaternion_wxyz(rotation_z(yaw))  # the project's own matrix -> quaternion
    assert np.allclose((qx, qy, qz, qw), (x, y, z, w), atol=1e-12) or np.allclose(
        (qx, qy, qz, qw), (-x, -y, -z, -w), atol=1e-12
    )
    assert math.isclose(qx * qx + qy * qy + qz * qz + qw * qw, 1.0)
    assert math.isclose(
        math.atan2(2 * qw * qz, 1 - 2 * qz * qz), math.atan2(math.sin(yaw), math.cos(yaw)), abs_tol=1e-12
    )


@pytest.mark.parametrize(
    "value, expected",
    [
        (None, None),
        (0.0, Stamp(0, 0)),
        (1.5, Stamp(1, 500_000_000)),
        (-1.7, Stamp(-2, 300_000_000)),
        ((1_700_000_000, 123_456_789), Stamp(1_700_000_000, 123_456_789)),
        (1_700_000_000.25, Stamp(1_700_000_000, 250_000_000)),
    ],
)
def test_stamps_split_as_ros_does(value, expected):
    assert Stamp.coerce(value) == expected


@pytest.mark.parametrize(
    "bad", [float("nan"), float("inf"), (1, 2, 3), (1, 1_000_000_000), (1.5, 0), "12", True]
)
def test_a_bad_stamp_is_refused(bad):
    with pytest.raises(ValueError):
        Stamp.coerce(bad)


def _message(typestore, msgtype: str, value: dict):
    """Build a rosbags message from a dict, walking the type's field definitions: a key the message
    does not define, or a field the dict lacks, is an error (so the layout is checked, not assumed)."""
    _, fields = typestore.fielddefs[msgtype]
    names = [name for name, _ in fields]
    assert sorted(value) == sorted(names), f"{msgtype}: dict has {sorted(value)}, the message defines {names}"
    kwargs = {}
    for name, (node_type, sub) in fields:
        if node_type == Nodetype.NAME:
            kwargs[name] = _message(typestore, sub, value[name])
        else:
            assert node_type == Nodetype.BASE and type(value[name]) is BASE_TYPES[sub[0]], (
                msgtype,
                name,
                sub,
                value[name],
            )
            kwargs[name] = value[name]
    return typestore.types[msgtype](**kwargs)


def _as_dict(message) -> dict | object:
    if not dataclasses.is_dataclass(message):
        return message
    return {
        f.name: _as_dict(getattr(message, f.name))
        for f in dataclasses.fields(message)
        if f.name != "__msgtype__"
    }


@pytest.mark.parametrize("store", ["ROS2_HUMBLE", "ROS2_JAZZY"])
def test_pose_stamped_round_trips_through_the_real_message_definition(store):
    typestore = typesys.get_typestore(getattr(typesys.Stores, store))
    goal = NavGoal(
        "map", Stamp(1_700_000_123, 456_000_000), 2.80, 1.13, -2.52, arm_reach=0.566, arm_lift=1.367
    )
    layout = goal.pose_stamped()
    message = _message(typestore, "geometry_msgs/msg/PoseStamped", layout)
    raw = typestore.serialize_cdr(message, "geometry_msgs/msg/PoseStamped")
    back = typestore.deserialize_cdr(raw, "geometry_msgs/msg/PoseStamped")
    assert _as_dict(back) == layout  # every field, float64 and int32/uint32 exactly
    assert back.header.frame_id == "map" and back.pose.position.z == 0.0
    assert math.isclose(2 * math.atan2(back.pose.orientation.z, back.pose.orientation.w), -2.52)


def test_the_yaml_is_the_message_and_carries_the_arm_as_comments():
    goal = NavGoal('odom "A"', Stamp(7, 8), 1.0, -2.0, 0.25, arm_reach=0.5, arm_lift=None)
    text = goal.to_ros_yaml()
    assert yaml.safe_load(text) == goal.pose_stamped()  # what `ros2 topic pub` parses
    assert "arm_reach: 0.5" in text and "arm_lift: null" in text
    assert all(line.startswith("#") for line in text.splitlines() if "arm_" in line)


def test_the_result_json_gains_nav_goal_and_keeps_its_fields():
    result = PipelineResult(
        "e",
        "default",
        "stretch",
        {"kind": "pick"},
        world_pose=(1.0, 2.0, 0.5),
        arm_reach=0.4,
        arm_lift=0.9,
        world_frame="odom",
        stamp=Stamp(3, 4),
    )
    doc = result.to_dict()
    plain = {f.name for f in dataclasses.fields(PipelineResult)}
    assert set(doc) == plain | {"nav_goal"}
    assert doc["world_pose"] == [1.0, 2.0, 0.5] and doc["arm_reach"] == 0.4
    assert doc["nav_goal"] == goal_from_pose((1.0, 2.0, 0.5), "odom", Stamp(3, 4), 0.4, 0.9).to_dict()
    assert doc["nav_goal"]["pose_stamped"]["header"] == {
        "stamp": {"sec": 3, "nanosec": 4},
        "frame_id": "odom",
    }
    failed = dataclasses.replace(result, status="failed", failed_stage="base_pose")
    assert failed.nav_goal() is None and failed.to_dict()["nav_goal"] is None
    json.dumps(doc)


# -- `unilm-nav run --print ros` on a real MuJoCo episode ---------------------------------------------------
@pytest.fixture(scope="module")
def mujoco_leg():
    from unilm_nav.eval.episodes import EpisodeSettings, regenerate
    from unilm_nav.eval.splits import get_split

    spec = next(s for s in get_split("smoke") if s.robot == "stretch" and s.kind == "pick")
    return regenerate(spec, EpisodeSettings(image_scale=0.5)).legs[0]


def _label_answers(path, labels) -> str:
    pose = labels.base_pose
    rows = [
        {"_meta": {"grammar": labels.point_format}},
        {"stage": "view_selection", "text": json.dumps({"ID": labels.view.best_view})},
        {"stage": "affordance", "text": labels.answer_text},
        {
            "stage": "base_pose",
            "text": json.dumps(
                {
                    "x": pose.pose_local[0],
                    "y": pose.pose_local[1],
                    "arm_reach": pose.arm_reach,
                    "arm_lift": pose.arm_lift,
                }
            ),
        },
    ]
    path.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    return str(path)


def test_run_print_ros_prints_the_goal_in_the_episode_frame(tmp_path, mujoco_leg, capsys):
    from unilm_nav.engine.api_inputs import View, make_episode
    from unilm_nav.engine.cli import main
    from unilm_nav.engine.episode import save_episode

    source = mujoco_leg.episode
    views = [
        View(o.rgb, o.depth, o.intrinsics, o.T_world_cam, o.base_pose, stamp=100.0 + 0.5 * k)
        for k, o in enumerate(source.observations)
    ]
    episode = make_episode(source.task, source.robot, views, world_frame="odom", episode_id=source.episode_id)
    folder = save_episode(episode, tmp_path / "episode")
    answers = _label_answers(tmp_path / "answers.jsonl", mujoco_leg.labels)
    out = tmp_path / "out"
    code = main(
        [
            "run",
            str(folder),
            "--backend",
            "replay",
            "--answers",
            answers,
            "--out",
            str(out),
            "--no-picture",
            "--print",
            "ros",
        ]
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err
    message = yaml.safe_load(captured.out)
    assert message["header"] == {"stamp": {"sec": 102, "nanosec": 0}, "frame_id": "odom"}  # the newest view's
    label = mujoco_leg.labels.base_pose.pose_world
    position, q = message["pose"]["position"], message["pose"]["orientation"]
    assert (position["x"], position["y"], position["z"]) == pytest.approx((label[0], label[1], 0.0), abs=1e-6)
    assert 2 * math.atan2(q["z"], q["w"]) == pytest.approx(label[2], abs=1e-6)
    saved = json.loads((out / "result.json").read_text())
    assert saved["nav_goal"]["pose_stamped"] == message
    assert saved["nav_goal"]["arm_reach"] == pytest.approx(mujoco_leg.labels.base_pose.arm_reach)
    # stderr: the progress lines (model load, each stage), then the summary; stdout holds the message only
    assert captured.err.splitlines()[-1].startswith(f"ok: view {mujoco_leg.labels.view.best_view},")


def test_run_print_ros_prints_nothing_when_the_episode_fails(tmp_path, mujoco_leg, capsys):
    from unilm_nav.engine.cli import main
    from unilm_nav.engine.episode import save_episode

    folder = save_episode(mujoco_leg.episode, tmp_path / "episode")
    answers = tmp_path / "answers.jsonl"
    answers.write_text(
        "\n".join(json.dumps({"stage": "view_selection", "text": "I cannot tell."}) for _ in range(5))
    )
    code = main(
        [
            "run",
            str(folder),
            "--backend",
            "replay",
            "--answers",
            str(answers),
            "--out",
            str(tmp_path / "o"),
            "--no-picture",
            "--print",
            "ros",
        ]
    )
    captured = capsys.readouterr()
    assert code == 3 and captured.out == ""
    summary = captured.err.splitlines()[-1]  # after the progress lines
    assert summary.startswith("failed:") and "view_selection" in summary

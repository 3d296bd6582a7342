"""A MuJoCo episode written as a robot's bag (ROS 2 sqlite3, ROS 2 MCAP, ROS 1) and read back with
``unilm-nav bag to-episode``: the same images, depth, intrinsics, poses and pipeline result."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.engine.cli import main
from unilm_nav.engine.episode import load_episode
from unilm_nav.engine.pipeline import Pipeline
from unilm_nav.engine.pipeline_config import get_preset
from unilm_nav.engine.robot_logs.synthetic_bag import (
    CAMERA_FRAME,
    COLOR_INFO_TOPIC,
    COMPRESSED_TOPIC,
    DEPTH_TOPICS,
    NS,
    RGB_TOPIC,
    T_map_odom,
)

RESULT_FIELDS = (
    "selected_view",
    "affordance_pixel",
    "target_base",
    "target_world",
    "local_pose",
    "world_pose",
    "arm_reach",
    "arm_lift",
)


def _to_episode(bag, out, *extra: str, rgb=RGB_TOPIC, depth=DEPTH_TOPICS["16UC1"]) -> int:
    return main(
        [
            "bag",
            "to-episode",
            str(bag.path),
            "--rgb-topic",
            rgb,
            "--depth-topic",
            depth,
            "--camera-info-topic",
            COLOR_INFO_TOPIC,
            "--out",
            str(out),
            "--task",
            "pick",
            "--object",
            "yellow cereal box",
            "--receptacle",
            "cabinet",
            *extra,
        ]
    )


def _before(stamp_ns: int) -> str:
    """``--before @stamp`` 1 ms after ``stamp_ns``: the exact decimal, no float rounding."""
    sec, nanosec = divmod(stamp_ns + 1_000_000, NS)
    return f"@{sec}.{nanosec:09d}"


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


@pytest.mark.parametrize("depth", ["16UC1", "32FC1"])
@pytest.mark.parametrize("rgb", ["raw", "compressed"])
@pytest.mark.parametrize("storage", ["sqlite3", "mcap", "ros1"])
def test_the_bag_gives_back_the_episode_and_its_pipeline_result(
    tmp_path, robot_bags, mujoco_leg, replay_answers, capsys, storage, rgb, depth
):
    bag, source = robot_bags[storage], mujoco_leg.episode
    out = tmp_path / "episode"
    code = _to_episode(
        bag,
        out,
        "--stride",
        str(bag.stride),
        "--before",
        _before(bag.view_stamps_ns[-1]),
        rgb=RGB_TOPIC if rgb == "raw" else COMPRESSED_TOPIC,
        depth=DEPTH_TOPICS[depth],
    )
    assert code == 0, capsys.readouterr().err
    assert f"wrote {out}: 5 views" in capsys.readouterr().out
    episode = load_episode(out)
    assert episode.extras["stamps"] == [list(divmod(s, NS)) for s in bag.view_stamps_ns]
    assert episode.extras["world_frame"] == "map" and episode.extras["source"]["camera_frame"] == CAMERA_FRAME
    assert (episode.task, episode.robot) == (source.task, "stretch")
    jpeg = rgb == "compressed" and storage == "mcap"
    for k, (got, want) in enumerate(zip(episode.observations, source.observations)):
        if jpeg:  # lossy: close, not equal
            assert np.abs(got.rgb.astype(int) - want.rgb).mean() < 2.0, k
        else:
            assert np.array_equal(got.rgb, want.rgb), k
        assert np.abs(got.depth - want.depth).max() <= (0.0005 + 1e-6 if depth == "16UC1" else 0.0), k
        assert got.intrinsics == want.intrinsics, k
        assert np.abs(got.T_world_cam - want.T_world_cam).max() < 1e-6, k
        assert got.base_pose[:2] == pytest.approx(want.base_pose[:2], abs=1e-6)
        assert abs(_wrap(got.base_pose[2] - want.base_pose[2])) < 1e-6

    run_out = tmp_path / "run"
    answers = replay_answers(tmp_path / "answers.jsonl", mujoco_leg.labels)
    assert (
        main(
            [
                "run",
                str(out),
                "--backend",
                "replay",
                "--answers",
                answers,
                "--out",
                str(run_out),
                "--no-picture",
            ]
        )
        == 0
    )
    result = json.loads((run_out / "result.json").read_text())
    direct = Pipeline(create_backend("replay", BackendConfig(answers=answers)), get_preset("default")).run(
        source
    )
    assert result["status"] == "ok" and direct.ok
    tolerance = 2e-3 if depth == "16UC1" else 1e-6  # millimetre depth moves the lifted point by < 1 mm
    for name in RESULT_FIELDS:
        assert result[name] == pytest.approx(getattr(direct, name), abs=tolerance), name
    assert result["nav_goal"]["pose_stamped"]["header"] == {
        "stamp": dict(zip(("sec", "nanosec"), divmod(bag.view_stamps_ns[-1], NS))),
        "frame_id": "map",
    }


def test_compressed_depth_png_reads_as_millimetres(tmp_path, robot_bags, mujoco_leg):
    bag = robot_bags["mcap"]
    out = tmp_path / "episode"
    assert (
        _to_episode(
            bag,
            out,
            "--stride",
            str(bag.stride),
            "--before",
            _before(bag.view_stamps_ns[-1]),
            depth=DEPTH_TOPICS["compressedDepth"],
        )
        == 0
    )
    for got, want in zip(load_episode(out).observations, mujoco_leg.episode.observations):
        assert np.abs(got.depth - want.depth).max() <= 0.0005 + 1e-6


def test_before_counts_from_the_bags_start_or_takes_a_stamp(tmp_path, robot_bags):
    from unilm_nav.engine.robot_logs.to_episode import BagEpisodeConfig, read_episode

    bag = robot_bags["sqlite3"]
    base = {
        "bag": str(bag.path),
        "rgb_topic": RGB_TOPIC,
        "depth_topic": DEPTH_TOPICS["32FC1"],
        "out": str(tmp_path / "e"),
        "object_name": "box",
        "receptacle_name": "cabinet",
        "stride": bag.stride,
    }
    relative = f"{(bag.view_stamps_ns[-1] + 1_000_000 - bag.start_ns) / NS:.6f}"
    assert read_episode(BagEpisodeConfig(**base, before=relative)).stamps_ns == bag.view_stamps_ns
    assert (
        read_episode(BagEpisodeConfig(**base, before=_before(bag.view_stamps_ns[-1]))).stamps_ns
        == bag.view_stamps_ns
    )
    newest = read_episode(BagEpisodeConfig(**{**base, "stride": 1}))  # no --before: the bag's last 5 frames
    assert newest.stamps_ns[0] > bag.view_stamps_ns[-1]  # the robot drove on after its last view
    gaps = np.diff(newest.stamps_ns) / 1e6
    assert np.all((gaps > 33.3 - 7) & (gaps < 33.3 + 7))  # consecutive 30 Hz frames, jittered


def test_world_frame_odom_gives_the_poses_in_odom(tmp_path, robot_bags, mujoco_leg):
    bag = robot_bags["ros1"]
    out = tmp_path / "episode"
    assert (
        _to_episode(
            bag,
            out,
            "--stride",
            str(bag.stride),
            "--before",
            _before(bag.view_stamps_ns[-1]),
            "--world-frame",
            "odom",
        )
        == 0
    )
    episode = load_episode(out)
    assert episode.extras["world_frame"] == "odom"
    for stamp, got, want in zip(bag.view_stamps_ns, episode.observations, mujoco_leg.episode.observations):
        T_odom_map = np.linalg.inv(T_map_odom(stamp, bag.start_ns))
        assert np.abs(got.T_world_cam - T_odom_map @ want.T_world_cam).max() < 1e-6


def test_a_camera_link_frame_is_refused_as_not_optical(tmp_path, robot_bags, capsys):
    bag = robot_bags["sqlite3"]
    code = _to_episode(
        bag,
        tmp_path / "e",
        "--stride",
        str(bag.stride),
        "--before",
        _before(bag.view_stamps_ns[-1]),
        "--camera-frame",
        "camera_link",
    )
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "camera_link in map" in err and "OpenCV optical" in err and "2.094 rad from where base_pose" in err


def test_bag_info_lists_topics_encodings_and_the_tf_tree(robot_bags, capsys):
    bag = robot_bags["mcap"]
    assert main(["bag", "info", str(bag.path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["storage"] == "ROS 2 mcap"
    topics = {t["topic"]: t for t in info["topics"]}
    image = topics[RGB_TOPIC]
    assert (image["type"], image["encoding"], image["width"], image["height"], image["frame_id"]) == (
        "sensor_msgs/msg/Image",
        "bgr8",
        240,
        320,
        CAMERA_FRAME,
    )
    assert image["count"] == bag.frames and 25 < image["rate_hz"] < 31
    assert topics[COMPRESSED_TOPIC]["format"] == "rgb8; jpeg compressed bgr8"
    assert topics[DEPTH_TOPICS["16UC1"]]["encoding"] == "16UC1"
    assert topics[DEPTH_TOPICS["32FC1"]]["encoding"] == "32FC1"
    assert (topics[COLOR_INFO_TOPIC]["width"], topics[COLOR_INFO_TOPIC]["height"]) == (240, 320)
    edges = {(e["parent"], e["child"]): e for e in info["tf"]}
    assert set(edges) == {
        ("map", "odom"),
        ("odom", "base_link"),
        ("base_link", "camera_link"),
        ("camera_link", CAMERA_FRAME),
        ("camera_link", "camera_depth_optical_frame"),
    }
    assert edges[("base_link", "camera_link")]["static"] and not edges[("map", "odom")]["static"]
    assert 45 < edges[("map", "odom")]["rate_hz"] < 55 and 95 < edges[("odom", "base_link")]["rate_hz"] < 105
    assert main(["bag", "info", str(bag.path)]) == 0
    text = capsys.readouterr().out
    assert (
        "ROS 2 mcap" in text
        and "map -> odom  (50.0 Hz" in text
        and "base_link -> camera_link  (static)" in text
    )

"""Fixtures: a real MuJoCo episode, written once per session into real bags by rosbags' own writers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

# Each storage carries the other encodings a robot might publish, so every decoder meets a real bag.
STORAGE_STREAMS = {
    "sqlite3": {"rgb_encoding": "rgb8", "compressed_format": "png"},
    "mcap": {"rgb_encoding": "bgr8", "compressed_format": "jpeg", "compressed_depth": True},
    "ros1": {"rgb_encoding": "bgra8", "compressed_format": "png", "compressed_depth": True},
}


@pytest.fixture(scope="session")
def mujoco_leg():
    """The Stretch pick leg of the smoke split, rendered at half size (240 x 320), with its labels."""
    from unilm_nav.eval.episodes import EpisodeSettings, regenerate
    from unilm_nav.eval.splits import get_split

    spec = next(s for s in get_split("smoke") if s.robot == "stretch" and s.kind == "pick")
    return regenerate(spec, EpisodeSettings(image_scale=0.5)).legs[0]


def bag_path(root: Path, storage: str, name: str = "bag") -> Path:
    return root / (f"{name}_{storage}.bag" if storage == "ros1" else f"{name}_{storage}")


@pytest.fixture(scope="session")
def robot_bags(tmp_path_factory, mujoco_leg):
    """storage -> ``WrittenBag`` of the MuJoCo leg (16UC1 and 32FC1 depth, raw and compressed RGB)."""
    from unilm_nav.engine.robot_logs.synthetic_bag import BagSpec, write_robot_bag

    root = tmp_path_factory.mktemp("bags")
    return {
        storage: write_robot_bag(
            mujoco_leg.episode, bag_path(root, storage), BagSpec(storage=storage, **streams)
        )
        for storage, streams in STORAGE_STREAMS.items()
    }


@pytest.fixture
def write_bag(tmp_path, mujoco_leg):
    """``write_bag(storage="sqlite3", **BagSpec fields)``: a fresh bag of the MuJoCo leg in this test's folder."""
    from unilm_nav.engine.robot_logs.synthetic_bag import BagSpec, write_robot_bag

    def write(storage: str = "sqlite3", **fields):
        return write_robot_bag(
            mujoco_leg.episode,
            bag_path(tmp_path, storage, f"bag{len(list(tmp_path.iterdir()))}"),
            BagSpec(storage=storage, **fields),
        )

    return write


@pytest.fixture(scope="session")
def replay_answers():
    """``replay_answers(path, labels)``: the leg's labels as recorded model answers (as tests/engine/test_api.py writes)."""

    def write(path: Path, labels) -> str:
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

    return write

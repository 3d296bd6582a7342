"""Synthetic episodes with exactly known geometry: for tests that assert exact numbers and benchmarks.

The camera sits where the robot config mounts it; depth is a fronto-parallel plane ``plane_depth``
metres in front of the camera, so the 3D point under any pixel has a closed form.
"""

from __future__ import annotations

import numpy as np

from .episode import Episode, Observation, Task
from .geometry.frames import base_pose_to_matrix
from .robots import get_robot

VIEW_YAW = 0.4


def view_base_pose(k: int) -> tuple[float, float, float]:
    return (1.0 + 0.2 * k, 0.5, VIEW_YAW)


def make_episode(
    robot_name: str = "stretch",
    task_kind: str = "pick",
    num_views: int = 5,
    plane_depth: float = 2.0,
    episode_id: str = "synthetic",
) -> Episode:
    robot = get_robot(robot_name)
    intrinsics = robot.intrinsics()
    rng = np.random.default_rng(0)
    observations = []
    for k in range(num_views):
        T_world_base = base_pose_to_matrix(*view_base_pose(k))
        rgb = rng.integers(0, 256, (intrinsics.height, intrinsics.width, 3), dtype=np.uint8)
        depth = np.full((intrinsics.height, intrinsics.width), plane_depth, dtype=np.float32)
        observations.append(
            Observation(
                rgb=rgb,
                depth=depth,
                intrinsics=intrinsics,
                T_world_cam=T_world_base @ robot.T_base_cam(),
                base_pose=view_base_pose(k),
            )
        )
    task = Task(
        task_kind,
        "cup",
        "table",
        "place the cup on the table, in front of the monitor" if task_kind == "place" else "",
    )
    return Episode(task=task, robot=robot_name, observations=tuple(observations), episode_id=episode_id)


def expected_point_in_base(robot_name: str, u: float, v: float, plane_depth: float = 2.0) -> np.ndarray:
    """Closed form: camera origin + depth * (ray with unit z) in the camera, moved into the base frame."""
    robot = get_robot(robot_name)
    K = robot.intrinsics()
    ray = np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
    T = robot.T_base_cam()
    return T[:3, :3] @ (plane_depth * ray) + T[:3, 3]

"""Checking a proposed base pose before driving there: footprint vs an obstacle map, and arm reach.

Beyond the paper (which names "rechecking" as future work): the map is built from the K depth
images the robot already has (points between ``floor_clearance`` and ``max_height`` above the floor
are obstacles), or given with the episode. Cells never seen count as free: the check catches what
the robot has seen, it does not make unseen space safe.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .geometry import transform_point, valid_depth_mask, world_to_base
from .geometry.camera import CameraIntrinsics
from .geometry.frames import base_pose_to_matrix
from .geometry.occupancy import OccupancyGrid, footprints_collide

__all__ = ["OccupancyGrid", "footprint_collides", "grid_from_depth", "pose_problems"]


def grid_from_depth(
    views: Sequence[tuple[np.ndarray, CameraIntrinsics, np.ndarray]],
    resolution: float = 0.05,
    floor_clearance: float = 0.05,
    max_height: float = 1.8,
    stride: int = 4,
    max_range: float = 6.0,
) -> OccupancyGrid:
    """Obstacle map from ``(depth, intrinsics, T_world_cam)`` views, every ``stride``-th pixel."""
    points = []
    for depth, intrinsics, T_world_cam in views:
        sub = depth[::stride, ::stride]
        vs, us = np.nonzero(valid_depth_mask(sub) & (sub < max_range))
        if len(us) == 0:
            continue
        z = sub[vs, us].astype(np.float64)
        u = us * stride + 0.5
        v = vs * stride + 0.5
        cam = np.stack(
            [(u - intrinsics.cx) / intrinsics.fx * z, (v - intrinsics.cy) / intrinsics.fy * z, z], axis=1
        )
        points.append(transform_point(T_world_cam, cam))
    if not points:
        return OccupancyGrid(np.zeros((1, 1), dtype=bool), (0.0, 0.0), resolution)
    cloud = np.concatenate(points)
    cloud = cloud[(cloud[:, 2] > floor_clearance) & (cloud[:, 2] < max_height)]
    if len(cloud) == 0:
        return OccupancyGrid(np.zeros((1, 1), dtype=bool), (0.0, 0.0), resolution)
    lo = cloud[:, :2].min(axis=0) - resolution
    hi = cloud[:, :2].max(axis=0) + resolution
    shape = np.ceil((hi - lo) / resolution).astype(int) + 1
    grid = np.zeros((shape[1], shape[0]), dtype=bool)
    cols = ((cloud[:, 0] - lo[0]) / resolution).astype(int)
    rows = ((cloud[:, 1] - lo[1]) / resolution).astype(int)
    grid[rows, cols] = True
    return OccupancyGrid(grid, (float(lo[0]), float(lo[1])), resolution)


def footprint_collides(
    grid: OccupancyGrid, pose: tuple[float, float, float], length: float, width: float, margin: float = 0.02
) -> bool:
    """Whether the ``length`` x ``width`` rectangle at world ``pose`` covers an occupied cell (cells
    off the grid were never seen and count as free)."""
    return bool(footprints_collide(grid, np.asarray(pose, dtype=np.float64)[None], length, width, margin)[0])


def pose_problems(
    robot,
    grid: OccupancyGrid | None,
    pose_world: tuple[float, float, float],
    target_world: np.ndarray,
    margin: float = 0.02,
) -> list[str]:
    """Plain-English problems with a pose (empty when it passes): collisions (the footprint grown by
    ``margin`` m) and reach."""
    problems = []
    if grid is not None and footprint_collides(
        grid, pose_world, robot.footprint_length, robot.footprint_width, margin
    ):
        problems.append("the robot's footprint there overlaps an obstacle seen in the depth images")
    target_base = world_to_base(base_pose_to_matrix(*pose_world), np.asarray(target_world, dtype=np.float64))
    reach = robot.reach_of(target_base)
    if reach > robot.arm.max_reach:
        problems.append(
            f"the target would be {reach:.2f} m from the arm's shoulder, beyond its maximum reach of "
            f"{robot.arm.max_reach:.2f} m: stand closer"
        )
    elif reach < robot.arm.min_reach:
        problems.append(
            f"the target would be only {reach:.2f} m from the arm's shoulder, closer than its minimum "
            f"reach of {robot.arm.min_reach:.2f} m: stand further away"
        )
    return problems

"""Driving the base to the pipeline's goal pose: a collision-free path for the robot, or a reason why not.

The robot drives kinematically along the planned path (``data_gen.navigation``, the planner episode
generation and labelling also use, for the same ``agent_radius``), so reaching the goal means: the
goal is inside the room, its footprint rectangle overlaps nothing on the scene's true occupancy grid,
and a path for the robot's disc exists from where object navigation ended.
"""

from __future__ import annotations

from dataclasses import dataclass

from unilm_nav.engine.pose_check import footprint_collides


@dataclass(frozen=True)
class DriveResult:
    success: bool
    reason: str = ""
    path_length_m: float | None = None


def drive_to_goal(grid, robot, start_pose, goal_pose, room=None) -> DriveResult:
    """Plan from ``start_pose`` to ``goal_pose`` (world ``(x, y, theta)``) on ``grid``; no motion if equal."""
    from unilm_nav.data_gen.navigation import NoPathError, plan_path

    x, y, _ = goal_pose
    if room is not None and not (room.x_min < x < room.x_max and room.y_min < y < room.y_max):
        return DriveResult(False, f"the goal ({x:.2f}, {y:.2f}) m is outside the room")
    if footprint_collides(grid, tuple(goal_pose), robot.footprint_length, robot.footprint_width):
        return DriveResult(False, "the goal pose puts the robot's footprint inside furniture or an obstacle")
    if abs(x - start_pose[0]) < 1e-6 and abs(y - start_pose[1]) < 1e-6:
        return DriveResult(True, "", 0.0)  # turning in place only
    try:
        path = plan_path(grid, start_pose[:2], (x, y), robot.agent_radius)
    except NoPathError as error:
        return DriveResult(False, f"no collision-free path to the goal: {error.reason}")
    return DriveResult(True, "", path.length)

"""Driving the base to the pipeline's goal pose: a collision-free drive for the robot, or a reason why not.

The robot drives kinematically along the planned path (``data_gen.navigation``, the planner episode
generation and labelling also use, for the same ``agent_radius``), so reaching the goal means: the
goal is inside the room, its footprint rectangle overlaps nothing on the scene's true occupancy grid,
a path for the robot's disc exists from where object navigation ended, and the robot's bodies (base,
stowed arm, held object) swept along that path in MuJoCo touch nothing (``data_gen.motion_check``:
the labeller runs the same ``LegChecks.drive``, so a labelled pose is driven to by construction).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class DriveResult:
    """``collisions``: the drive's ``MotionCheck.to_dict()`` (empty when no drive was checked)."""

    success: bool
    reason: str = ""
    path_length_m: float | None = None
    collisions: dict = field(default_factory=dict)


def drive_to_goal(grid, robot, start_pose, goal_pose, room=None, checks=None) -> DriveResult:
    """Plan from ``start_pose`` to ``goal_pose`` (world ``(x, y, theta)``) on ``grid`` and, with
    ``checks`` (the leg's ``motion_check.LegChecks``), sweep the robot along the path in MuJoCo."""
    from unilm_nav.data_gen.motion_check import DriveRefused, check_drive, plan_drive

    try:
        path = plan_drive(grid, robot, start_pose, goal_pose, room)
    except DriveRefused as error:
        return DriveResult(False, str(error))
    length = 0.0 if path is None else path.length  # None: turning in place only
    if checks is None:
        return DriveResult(True, "", length)
    drive = check_drive(checks.checker, robot, start_pose, goal_pose, path)
    return DriveResult(drive.clear, drive.describe(drive.steps), length, drive.to_dict())

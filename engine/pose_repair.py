"""Repairing a base pose the checks reject: the nearest pose, around the target, that passes them.

Why: a small model's base pose often stands in the right direction from the target but too far
away (beyond the arm's reach) or on furniture. ``pose_check.pose_problems`` names the problem;
``verify_pose`` re-asks the model once, which a model that cannot do better does not fix. The
repair keeps what the model chose (the side of the target to stand on: its bearing) and moves the
base onto the ring where the target sits at ``fraction`` of the arm's reach, facing it; if the
footprint collides there with what the depth views show, it turns around the target in
``step_deg`` steps, nearest bearing first, and tries the next reach fraction last. The first pose
with no problems wins; none: the model's pose is kept with its problems recorded.

Only the depth views' obstacle map and the robot's geometry are used (no labels, no model call).
Cells the views never saw count as free (``pose_check``), so a repaired pose may still be blocked
by furniture no view showed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from unilm_nav.errors import UserError

from .geometry import heading_to_face, wrap_angle
from .geometry.occupancy import clearance_map
from .pose_check import OccupancyGrid, pose_problems


class RepairConfigError(UserError, ValueError):
    """A ``RepairConfig`` field out of range; the message names the field and the value."""


@dataclass(frozen=True)
class RepairConfig:
    """``fractions``: reach fractions tried, in order (the labels aim at 70-80 %); ``step_deg``: the
    bearing step; ``max_turn_deg``: how far from the model's bearing the repair may go;
    ``footprint_margin``: how much the footprint is grown for the repaired pose's collision check
    (the map has 5 cm cells and holes where no view looked)."""

    fractions: tuple[float, ...] = (0.75, 0.65, 0.85)
    step_deg: float = 10.0
    max_turn_deg: float = 180.0
    footprint_margin: float = 0.1

    def __post_init__(self) -> None:
        numbers = (int, float, np.integer, np.floating)
        if (
            not isinstance(self.fractions, tuple)
            or not self.fractions
            or not all(isinstance(f, numbers) and 0.0 < f <= 1.0 for f in self.fractions)
        ):
            raise RepairConfigError(
                f"RepairConfig.fractions must be a non-empty tuple of reach fractions in (0, 1], "
                f"got {self.fractions!r}"
            )
        if not (isinstance(self.step_deg, numbers) and 0.0 < self.step_deg <= 180.0):
            raise RepairConfigError(
                f"RepairConfig.step_deg must be in (0, 180] degrees, got {self.step_deg!r}"
            )
        if not (isinstance(self.max_turn_deg, numbers) and 0.0 <= self.max_turn_deg <= 180.0):
            raise RepairConfigError(
                f"RepairConfig.max_turn_deg must be in [0, 180] degrees, got {self.max_turn_deg!r}"
            )
        if not (isinstance(self.footprint_margin, numbers) and 0.0 <= self.footprint_margin < math.inf):
            raise RepairConfigError(
                f"RepairConfig.footprint_margin must be a finite margin >= 0 (m), got "
                f"{self.footprint_margin!r}"
            )


@dataclass(frozen=True)
class RepairResult:
    """``pose_world``: the pose to use; ``repaired``: whether it differs from the model's;
    ``problems``: what was wrong with the model's pose (empty: it passed); ``turn_deg`` and
    ``fraction``: where on the ring the repair stands."""

    pose_world: tuple[float, float, float]
    repaired: bool
    problems: tuple[str, ...]
    turn_deg: float | None = None
    fraction: float | None = None

    def to_dict(self) -> dict:
        return {
            "pose_world": list(self.pose_world),
            "repaired": self.repaired,
            "problems": list(self.problems),
            "turn_deg": self.turn_deg,
            "fraction": self.fraction,
        }


def pose_facing(
    robot, target_world: np.ndarray, heading: float, fraction: float
) -> tuple[float, float, float]:
    """The world pose with yaw ``heading`` whose ideal reach point (``robot.reach_point``) is the target."""
    p = robot.reach_point(fraction, height=float(target_world[2]))
    c, s = math.cos(heading), math.sin(heading)
    x = float(target_world[0]) - (c * p[0] - s * p[1])
    y = float(target_world[1]) - (s * p[0] + c * p[1])
    return x, y, wrap_angle(heading)


def _turns(cfg: RepairConfig):
    yield 0.0
    k = 1
    while k * cfg.step_deg <= cfg.max_turn_deg + 1e-9:
        yield k * cfg.step_deg
        if k * cfg.step_deg < 180.0 - 1e-9:
            yield -k * cfg.step_deg
        k += 1


class _DiscMap:
    """Where the robot's planner disc (``robot.agent_radius``) fits on the depth map, and which of
    those cells connect to where the robot stands: a pose the planner cannot drive to is no repair.
    Cells off the map were never seen and count as free, as in ``pose_check``."""

    def __init__(self, grid: OccupancyGrid | None, radius: float, start_xy):
        import cv2

        self.grid, self.radius = grid, radius
        if grid is None:
            return
        self.fits = clearance_map(grid, outside_occupied=False) >= radius
        _, self.component = cv2.connectedComponents(self.fits.astype(np.uint8), connectivity=8)
        start = self._cell(start_xy) if start_xy is not None else None
        self.start_component = self.component[start] if start is not None and self.fits[start] else None

    def _cell(self, xy) -> tuple[int, int] | None:
        row, col = self.grid.cell_of(float(xy[0]), float(xy[1]))
        inside = 0 <= row < self.grid.shape[0] and 0 <= col < self.grid.shape[1]
        return (row, col) if inside else None

    def problems(self, pose_world) -> list[str]:
        if self.grid is None:
            return []
        cell = self._cell(pose_world)
        if cell is None:
            return []
        if not self.fits[cell]:
            return [
                f"the base there is closer than the robot's {self.radius:.2f} m clearance radius to an obstacle "
                f"seen in the depth images"
            ]
        if self.start_component is not None and self.component[cell] != self.start_component:
            return ["no path the depth images show leads there from where the robot stands"]
        return []


def repair_pose(
    robot,
    grid: OccupancyGrid | None,
    pose_world: tuple[float, float, float],
    target_world,
    cfg: RepairConfig = RepairConfig(),
    start_xy=None,
) -> RepairResult:
    """The model's ``pose_world`` if it passes the checks, else the nearest passing pose (module
    docstring). The checks: ``pose_check.pose_problems`` (footprint, reach) and, on the depth map,
    room for the planner's disc and a path from ``start_xy`` (where the robot stands; None: no path check)."""
    target = np.asarray(target_world, dtype=np.float64).reshape(3)
    if not (np.all(np.isfinite(target)) and all(math.isfinite(v) for v in pose_world)):
        raise ValueError(
            f"repair_pose needs a finite pose and target; got {pose_world} and {target.tolist()}"
        )
    room = _DiscMap(grid, robot.agent_radius, start_xy)
    problems = tuple(
        pose_problems(robot, grid, pose_world, target, cfg.footprint_margin) + room.problems(pose_world)
    )
    if not problems:
        return RepairResult(tuple(float(v) for v in pose_world), False, ())
    # The model's bearing: the direction the robot's manipulation axis points from its pose to the target.
    try:
        heading = heading_to_face(pose_world[:2], target[:2], robot.arm.mount_angle)
    except ValueError:  # the pose stands on the target: no bearing, keep its yaw
        heading = float(pose_world[2])
    for fraction in cfg.fractions:
        for turn in _turns(cfg):
            candidate = pose_facing(robot, target, heading + math.radians(turn), fraction)
            if not room.problems(candidate) and not pose_problems(
                robot, grid, candidate, target, cfg.footprint_margin
            ):
                return RepairResult(candidate, True, problems, turn, fraction)
    return RepairResult(tuple(float(v) for v in pose_world), False, problems)

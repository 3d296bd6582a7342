"""The robot's motions in a leg, checked for collisions in MuJoCo: one implementation for the labeller
and the benchmark's scorer, so a labelled leg passes the scorer's checks by construction.

OVMM fails an episode on any robot–scene collision. A leg here has two motions under the method's
control, each sampled into configurations that ``arm_clearance.RobotSceneChecker`` tests (every robot
body against the scene, contacts deeper than ``PENETRATION_TOLERANCE`` count):

- the drive (``plan_drive``, ``check_drive``): the goal must be in the room, its footprint free on the
  true occupancy grid and a path for the robot's disc must exist (``navigation.plan_path``); the base
  then moves along that path from the leg's start pose to the goal with the arm stowed (the held
  object in the gripper for place). Samples every ``DRIVE_STEP`` m of path; the heading turns
  steadily, the shortest way, from the start heading to the goal heading in proportion to the
  distance driven (a turn in place is sampled so the body's outer point moves ``DRIVE_STEP`` m);
- the arm (``check_arm``): at the goal pose, from stow (``stow_configuration``) to the IK solution
  for the hand point (pick: the grasp point; place: the release point, ``place_carry_point``), in
  joint space, straight for a serial arm, lift-then-unfold-then-extend for Stretch's telescoping arm,
  sampled so no arm point moves more than ``ARM_STEP`` m between samples. Pick may touch the target
  along the way (the gripper closes on it); place may touch nothing, the held object included. Only
  the arm and the held object count here: the base stands still, and its pose is the drive's last
  sample.

IK is ``solve_position_ik`` with its fixed starts and ``IK_TOLERANCE``, given the hand point in the goal
pose's base frame computed the same way on both sides, so both get the same joint values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .arm_clearance import PARTS, Contact, RobotSceneChecker, place_carry_point

IK_TOLERANCE = 0.01  # m between the grasp centre and the hand point
DRIVE_STEP = 0.05  # m of path between drive samples
ARM_STEP = 0.02  # m: the most an arm point moves between two arm samples
STOW_ABOVE_BODY = 0.2  # m: Stretch's stowed grasp centre above the body's top
ARM_PARTS = ("arm", "held")  # the base stands still while the arm moves: its pose is the drive's


class DriveRefused(ValueError):
    """The goal cannot be driven to at all (outside the room, footprint on an obstacle, no path)."""


@dataclass(frozen=True)
class MotionCheck:
    """One motion's verdict: ``steps`` configurations checked, how many collided and their contact
    points in all, the first colliding step (0-based) and its deepest contact, the deepest
    penetration over the motion (m) and every entity hit."""

    motion: str  # "drive" | "arm"
    steps: int
    colliding_steps: int = 0
    contacts: int = 0
    first_step: int | None = None
    first: Contact | None = None
    entities: tuple[str, ...] = ()
    deepest_m: float = 0.0

    @property
    def clear(self) -> bool:
        return self.contacts == 0

    def describe(self, total: int | None = None) -> str:
        if self.clear:
            return ""
        what = {"drive": "while driving to the goal", "arm": "on the arm's way from stow"}[self.motion]
        body = {"base": "base", "arm": "arm", "held": "held object"}[self.first.part]
        of = f" of {total}" if total else ""
        return (
            f"the robot's {body} hits {self.first.entity} {what} (from step {self.first_step + 1}{of}, "
            f"{self.colliding_steps} steps in collision, up to {100 * self.deepest_m:.1f} cm deep)"
        )

    def to_dict(self) -> dict:
        return {
            "steps": self.steps,
            "colliding_steps": self.colliding_steps,
            "contacts": self.contacts,
            "first_step": self.first_step,
            "first": None if self.first is None else self.first.to_dict(),
            "entities": list(self.entities),
            "deepest_m": round(self.deepest_m, 4),
        }


@dataclass(frozen=True)
class ArmCheck:
    """``ik`` for the hand point (``target_base``, m, goal base frame); ``motion`` None when IK failed."""

    ik: object  # engine.geometry.ik.IKResult
    target_base: np.ndarray
    motion: MotionCheck | None


def hand_point(kind: str, point_world, object_half_height: float = 0.0) -> np.ndarray:
    """Where the grasp centre goes (m, world): the grasp point (pick) or the release point (place)."""
    point = np.asarray(point_world, dtype=np.float64).reshape(3)
    return point.copy() if kind == "pick" else place_carry_point(point, object_half_height)


def stow_configuration(robot) -> dict[str, float]:
    """The arm as it rides along a drive: Stretch retracted, its gripper folded back over the base,
    the grasp centre ``STOW_ABOVE_BODY`` m above the body; a serial arm at ``home_q`` (mid-range if
    the robot file gives none)."""
    arm = robot.arm
    if arm.kind == "telescoping":
        lift = float(np.clip(robot.body_height + STOW_ABOVE_BODY - arm.shoulder[2], *arm.lift_range))
        return {"lift": lift, "extension": float(arm.extension_range[0]), "wrist_yaw": math.pi}
    lo, hi = arm.serial.lower, arm.serial.upper
    home = np.asarray(arm.home_q, dtype=np.float64) if arm.home_q else (lo + hi) / 2
    return dict(zip(arm.serial.joint_names, (float(v) for v in np.clip(home, lo, hi))))


def _waypoints(robot, target: dict[str, float]) -> list[dict[str, float]]:
    stow = {"base_yaw": target.get("base_yaw", 0.0), **stow_configuration(robot)}
    if robot.arm.kind != "telescoping":
        return [stow, {**stow, **target}]
    lifted = {**stow, "lift": target["lift"]}
    unfolded = {**lifted, "wrist_yaw": 0.0}
    return [stow, lifted, unfolded, {**unfolded, **target, "wrist_yaw": 0.0}]


def arm_configurations(robot, target: dict[str, float], held_radius: float = 0.0) -> list[dict[str, float]]:
    """Stow to ``target`` (IK joint name -> value) in joint space (module docstring): the samples,
    stow first, target last. A hinge moving ``dq`` rad moves an arm point by at most ``dq`` times its
    lever (the reach plus the held object for a serial joint, the gripper for Stretch's wrist), a
    slide by its travel; joints moving together add up, so the sum bounds every point's step."""
    arm = robot.arm
    levers = {"lift": 1.0, "extension": 1.0, "base_yaw": arm.max_reach + held_radius}
    levers["wrist_yaw"] = arm.gripper_offset + held_radius
    points = _waypoints(robot, target)
    samples = [points[0]]
    for a, b in zip(points, points[1:]):
        moved = sum(abs(b[j] - a[j]) * levers.get(j, arm.max_reach + held_radius) for j in b)
        n = max(1, math.ceil(moved / ARM_STEP))
        samples += [{j: a[j] + (b[j] - a[j]) * k / n for j in b} for k in range(1, n + 1)]
    return samples


def drive_poses(robot, start_pose, goal_pose, path=None) -> np.ndarray:
    """N x 3 world base poses along ``path`` (a ``navigation.Path``; None: a turn in place at the goal)
    from ``start_pose`` to ``goal_pose`` (module docstring: spacing and heading)."""
    from unilm_nav.engine.geometry import wrap_angle

    start_theta, goal_theta = float(start_pose[2]), float(goal_pose[2])
    turn = wrap_angle(goal_theta - start_theta)
    length = 0.0 if path is None else float(path.length)
    n = max(1, math.ceil(length / DRIVE_STEP), math.ceil(abs(turn) * robot.agent_radius / DRIVE_STEP)) + 1
    fractions = np.linspace(0.0, 1.0, n)
    if path is None:
        xy = np.repeat(np.asarray(goal_pose[:2], dtype=np.float64)[None], n, axis=0)
    else:
        xy = np.array([path.point_at(f * length)[0] for f in fractions])
    return np.column_stack([xy, start_theta + turn * fractions])


def sweep(
    checker: RobotSceneChecker,
    motion: str,
    poses,
    configurations,
    allowed=(),
    stop_at_first=False,
    parts=PARTS,
) -> MotionCheck:
    """Check each (pose, configuration) pair in order (one pose or one configuration is broadcast),
    counting the contacts of the robot ``parts`` only."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    n = max(len(poses), len(configurations))
    first_step, first, entities, steps, contacts, colliding, deepest = None, None, [], 0, 0, 0, 0.0
    for k in range(n):
        pose = poses[k if len(poses) > 1 else 0]
        configuration = configurations[k if len(configurations) > 1 else 0]
        found = checker.contacts(pose, configuration, tuple(allowed), parts)
        steps += 1
        if found:
            colliding, contacts = colliding + 1, contacts + len(found)
            entities += sorted({c.entity for c in found} - set(entities))
            deepest = max(deepest, *(c.depth_m for c in found))
            if first is None:
                first_step, first = k, max(found, key=lambda c: c.depth_m)
            if stop_at_first:
                break
    return MotionCheck(motion, steps, colliding, contacts, first_step, first, tuple(entities), deepest)


def plan_drive(grid, robot, start_pose, goal_pose, room=None):
    """The path the base drives from ``start_pose`` to ``goal_pose`` (world ``(x, y, theta)``), None
    for a turn in place; raises ``DriveRefused`` with the reason when the goal cannot be driven to."""
    from unilm_nav.engine.pose_check import footprint_collides

    from .navigation import NoPathError, plan_path

    x, y, _ = goal_pose
    if room is not None and not (room.x_min < x < room.x_max and room.y_min < y < room.y_max):
        raise DriveRefused(f"the goal ({x:.2f}, {y:.2f}) m is outside the room")
    if footprint_collides(grid, tuple(goal_pose), robot.footprint_length, robot.footprint_width):
        raise DriveRefused("the goal pose puts the robot's footprint inside furniture or an obstacle")
    if abs(x - start_pose[0]) < 1e-6 and abs(y - start_pose[1]) < 1e-6:
        return None
    try:
        return plan_path(grid, start_pose[:2], (x, y), robot.agent_radius)
    except NoPathError as error:
        raise DriveRefused(f"no collision-free path to the goal: {error.reason}") from None


def check_drive(
    checker: RobotSceneChecker, robot, start_pose, goal_pose, path, stop_at_first=False
) -> MotionCheck:
    """The drive along ``path`` (``plan_drive``'s) with the arm stowed, nothing allowed to touch."""
    poses = drive_poses(robot, start_pose, goal_pose, path)
    return sweep(checker, "drive", poses, [stow_configuration(robot)], (), stop_at_first)


def check_arm(
    checker: RobotSceneChecker, robot, pose_world, hand_world, allowed=(), stop_at_first=False
) -> ArmCheck:
    """IK at ``pose_world`` for ``hand_world`` (m, world), then the arm's motion from stow to it."""
    from unilm_nav.engine.geometry import world_to_base
    from unilm_nav.engine.geometry.frames import base_pose_to_matrix
    from unilm_nav.engine.geometry.ik import solve_position_ik

    target_base = world_to_base(base_pose_to_matrix(*pose_world), np.asarray(hand_world, dtype=np.float64))
    ik = solve_position_ik(robot, target_base, tolerance_m=IK_TOLERANCE)
    if not ik.success:
        return ArmCheck(ik, target_base, None)
    held = 0.0 if checker.held is None else checker.held.radius
    configurations = arm_configurations(robot, dict(zip(ik.joint_names, ik.q)), held)
    motion = sweep(checker, "arm", [pose_world], configurations, allowed, stop_at_first, ARM_PARTS)
    return ArmCheck(ik, target_base, motion)


@dataclass(frozen=True)
class LegChecks:
    """The collision checks one leg is held to, built from the leg's target the same way by the labeller
    and the scorer: pick may touch ``allowed`` (the target) with the arm; place carries ``checker.held``
    and releases it at ``object_half_height`` + ``RELEASE_HEIGHT`` above the point."""

    checker: RobotSceneChecker
    robot: object
    kind: str  # "pick" | "place"
    allowed: tuple[str, ...] = ()
    object_half_height: float = 0.0

    @classmethod
    def of_target(cls, scene, robot, target) -> LegChecks:
        """For an ``approach.Target`` in ``scene`` (the scene the leg runs in)."""
        from .arm_clearance import HeldObject

        if target.kind == "pick":
            return cls(RobotSceneChecker(scene, robot), robot, "pick", (target.entity,))
        held = HeldObject(float(target.held_radius), float(target.object_half_height))
        return cls(RobotSceneChecker(scene, robot, held), robot, "place", (), held.half_height)

    def arm(self, pose_world, point_world, stop_at_first: bool = False) -> ArmCheck:
        """IK and the arm's motion from stow at ``pose_world`` to the hand point for ``point_world``."""
        hand = hand_point(self.kind, point_world, self.object_half_height)
        return check_arm(self.checker, self.robot, pose_world, hand, self.allowed, stop_at_first)

    def drive(self, grid, start_pose, goal_pose, room=None, stop_at_first: bool = False):
        """``(path, MotionCheck)`` of the drive; raises ``DriveRefused``."""
        path = plan_drive(grid, self.robot, start_pose, goal_pose, room)
        return path, check_drive(self.checker, self.robot, start_pose, goal_pose, path, stop_at_first)

    def final_pose_clear(self, poses, target_base) -> list[str | None]:
        """Per base pose (N x 3 world, all with the point at ``target_base`` in their base frame, as on
        one ring of ``labels.base_pose``): the entity the robot meets with its arm at the hand point,
        or None. The labeller's cheap first filter; ``refusal`` then checks the motions."""
        hand = hand_point(self.kind, target_base, self.object_half_height)
        from unilm_nav.engine.geometry.ik import solve_position_ik

        ik = solve_position_ik(self.robot, hand, tolerance_m=IK_TOLERANCE)
        if not ik.success:
            return ["(hand point out of reach)"] * len(poses)
        return self.checker.colliding(poses, ik.joint_names, ik.q, self.allowed)

    def refusal(self, grid, start_pose, pose_world, point_world, room=None) -> str | None:
        """Why the scorer would fail a leg driving from ``start_pose`` to ``pose_world`` to manipulate at
        ``point_world`` on a collision, no path or IK (a short reason), or None if it would not."""
        try:
            _, drive = self.drive(grid, start_pose, pose_world, room, stop_at_first=True)
        except DriveRefused:
            return "drive_refused"
        if not drive.clear:
            return f"drive:{drive.first.part}:{drive.first.entity}"
        arm = self.arm(pose_world, point_world, stop_at_first=True)
        if arm.motion is None:
            return "ik"
        return None if arm.motion.clear else f"arm:{arm.motion.first.part}:{arm.motion.first.entity}"

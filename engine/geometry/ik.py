"""Position IK for a robot's grasp centre: can the arm put its grasp centre at a base-frame point?

Used by labelling (is a candidate base pose feasible?) and evaluation. Two solvers behind one
function: Stretch's lift + telescoping arm has a closed form; a serial arm (the Z1) uses damped
least squares on a Pinocchio model built from a URDF generated in code (``serial_arm_urdf``),
with joint limits enforced by clamping every step and several deterministic starts.

``q`` always starts with ``base_yaw`` (radians): the in-place base turn the solution assumes,
0 unless ``rotate_base=True``. Targets are base-frame points in metres; errors are metres.
Pinocchio is imported on first use of a serial arm, so importing this module stays cheap.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .frames import rotation_z
from .planar import heading_to_face, wrap_angle
from .serial_arm import TOOL_FRAME, SerialArm, serial_arm_urdf

if TYPE_CHECKING:
    from ..robots import RobotConfig

_DAMPING = 1e-2
_MAX_STEP_RAD = 0.3
_ITERATIONS = 200
_RANDOM_STARTS = 8


@dataclass(frozen=True)
class IKResult:
    """``success`` when the grasp centre lands within tolerance of the target.

    ``q`` pairs with ``joint_names`` (radians for revolute joints, metres for lift and extension);
    ``error_m`` is the remaining distance (metres) between grasp centre and target at ``q``, which
    is within limits even when the solve fails (the closest configuration found).
    """

    success: bool
    q: tuple[float, ...]
    joint_names: tuple[str, ...]
    error_m: float
    message: str = ""


def solve_position_ik(
    robot: RobotConfig,
    target_in_base: np.ndarray,
    *,
    rotate_base: bool = False,
    tolerance_m: float = 0.005,
) -> IKResult:
    """Joint values putting ``robot``'s grasp centre at ``target_in_base`` (metres, base frame).

    With ``rotate_base`` the base may first turn in place to face the target
    (``heading_to_face`` from the base origin with the arm's mount angle); otherwise the base stays
    as it is, which is how a chosen goal pose is checked.
    """
    target = np.asarray(target_in_base, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(target)):
        raise ValueError(f"IK target must be finite metres in the base frame, got {target.tolist()}")
    yaw = 0.0
    if rotate_base and math.hypot(target[0], target[1]) > 1e-9:
        yaw = heading_to_face((0.0, 0.0), target[:2], robot.arm.mount_angle)
    local = rotation_z(-yaw) @ target  # the target in the turned base frame
    if robot.arm.kind == "telescoping":
        names, q, err = _solve_telescoping(robot, local)
    elif robot.arm.kind == "serial":
        names, q, err = _solve_serial(robot.arm.serial, robot.arm.home_q, local)
    else:
        raise ValueError(f"robot {robot.name!r}: unknown arm kind {robot.arm.kind!r} (telescoping | serial)")
    ok = err <= tolerance_m
    message = (
        ""
        if ok
        else (
            f"closest grasp centre is {err:.3f} m from the target {np.round(target, 3).tolist()} m "
            f"(tolerance {tolerance_m} m); reach {robot.reach_of(local):.3f} m vs "
            f"{robot.arm.min_reach}-{robot.arm.max_reach} m"
        )
    )
    return IKResult(ok, (yaw, *q), ("base_yaw", *names), float(err), message)


def telescoping_grasp_point(robot: RobotConfig, lift: float, extension: float) -> np.ndarray:
    """Grasp-centre position (metres, base frame) of a telescoping arm at ``lift`` and ``extension``."""
    arm = robot.arm
    p = np.asarray(arm.shoulder, dtype=np.float64) + (extension + arm.gripper_offset) * arm.direction
    p[2] = arm.shoulder[2] + lift
    return p


def _solve_telescoping(robot: RobotConfig, target: np.ndarray) -> tuple[tuple[str, ...], tuple, float]:
    """Closed form: lift = z - grasp height at lift 0; extension = distance along the arm - standoff."""
    arm = robot.arm
    along = float(np.dot(target - np.asarray(arm.shoulder), arm.direction))
    lift = float(np.clip(target[2] - arm.shoulder[2], *arm.lift_range))
    extension = float(np.clip(along - arm.gripper_offset, *arm.extension_range))
    err = float(np.linalg.norm(telescoping_grasp_point(robot, lift, extension) - target))
    return ("lift", "extension"), (lift, extension), err


@functools.lru_cache(maxsize=8)
def _pinocchio_model(arm: SerialArm):
    """Pinocchio model and tool frame id of a serial arm (built once per arm)."""
    import pinocchio as pin

    model = pin.buildModelFromXML(serial_arm_urdf(arm))
    if model.nq != len(arm.joints):
        raise RuntimeError(f"URDF for {arm.joint_names} built a model with nq={model.nq}")
    return model, model.getFrameId(TOOL_FRAME)


def _starts(arm: SerialArm, home_q: tuple[float, ...], target: np.ndarray) -> list[np.ndarray]:
    """Deterministic initial guesses: home (turned towards the target), mid-range, seeded random."""
    lo, hi = arm.lower, arm.upper
    home = np.clip(np.asarray(home_q if home_q else (lo + hi) / 2, dtype=np.float64), lo, hi)
    toward = home.copy()
    if arm.joints[0].axis == (0.0, 0.0, 1.0):
        rel = rotation_z(-arm.mount_yaw) @ (target - np.asarray(arm.mount_xyz))
        toward[0] = np.clip(wrap_angle(math.atan2(rel[1], rel[0])), lo[0], hi[0])
    rng = np.random.default_rng(0)
    randoms = [rng.uniform(lo, hi) for _ in range(_RANDOM_STARTS)]
    for q in randoms:
        q[0] = toward[0]
    return [toward, home, (lo + hi) / 2, *randoms]


def _solve_serial(
    arm: SerialArm, home_q: tuple[float, ...], target: np.ndarray
) -> tuple[tuple[str, ...], tuple, float]:
    """Damped least squares on position, clamped to joint limits, best of several starts."""
    import pinocchio as pin

    model, frame = _pinocchio_model(arm)
    data = model.createData()
    lo, hi = arm.lower, arm.upper
    best_q, best_err = None, math.inf
    for q in _starts(arm, home_q, target):
        for _ in range(_ITERATIONS):
            pin.framesForwardKinematics(model, data, q)
            residual = target - data.oMf[frame].translation
            err = float(np.linalg.norm(residual))
            if err < 1e-4:
                break
            J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)[:3]
            dq = J.T @ np.linalg.solve(J @ J.T + _DAMPING**2 * np.eye(3), residual)
            scale = max(1.0, float(np.abs(dq).max()) / _MAX_STEP_RAD)
            q = np.clip(q + dq / scale, lo, hi)
        pin.framesForwardKinematics(model, data, q)
        err = float(np.linalg.norm(target - data.oMf[frame].translation))
        if err < best_err:
            best_q, best_err = q.copy(), err
        if best_err < 1e-4:
            break
    return arm.joint_names, tuple(float(v) for v in best_q), best_err

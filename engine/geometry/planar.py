"""Planar base poses ``(x, y, theta)``: angle wrapping, facing a target, local <-> world.

Conventions (DESIGN): metres; ``theta`` in radians counter-clockwise from the frame's +x; a base
frame is REP-103 (x forward, y left). The model answers base poses *local* to the selected view's
base frame; evaluation and planning need them in the world frame.
"""

from __future__ import annotations

import math

import numpy as np

from .frames import base_pose_to_matrix


def wrap_angle(angle: float) -> float:
    """``angle`` (radians) wrapped to ``(-pi, pi]``: ``pi`` stays ``pi``, ``-pi`` becomes ``pi``."""
    if not math.isfinite(angle):
        raise ValueError(f"cannot wrap a non-finite angle {angle!r} rad")
    wrapped = math.fmod(angle + math.pi, 2.0 * math.pi)
    if wrapped <= 0.0:
        wrapped += 2.0 * math.pi
    return wrapped - math.pi


def heading_to_face(
    point_xy_from: tuple[float, float] | np.ndarray,
    target_xy: tuple[float, float] | np.ndarray,
    mount_angle: float,
) -> float:
    """Base yaw (radians, in ``(-pi, pi]``) that points the robot's *manipulation* direction at a target.

    The arm extends along the base-frame direction ``(cos mount_angle, sin mount_angle)``: 0 for an
    arm reaching forward (+x), ``-pi/2`` for Stretch, whose telescoping arm extends to the robot's
    right (base -y). With the base at ``point_xy_from`` the manipulation direction in the frame is
    ``theta + mount_angle``; setting it to the bearing of the target gives

        ``theta = atan2(ty - py, tx - px) - mount_angle``

    so for Stretch ``theta = bearing + pi/2``: the robot stands side-on, the target on its right.
    Both points are in the same frame (world, or a base frame for a relative turn), metres.
    """
    px, py = float(point_xy_from[0]), float(point_xy_from[1])
    tx, ty = float(target_xy[0]), float(target_xy[1])
    if math.hypot(tx - px, ty - py) < 1e-9:
        raise ValueError(
            f"heading_to_face: target ({tx}, {ty}) coincides with the base position ({px}, {py}); "
            "no direction to face"
        )
    return wrap_angle(math.atan2(ty - py, tx - px) - mount_angle)


def local_pose_to_world(
    T_world_base_view: np.ndarray, x: float, y: float, theta: float
) -> tuple[float, float, float]:
    """World pose ``(X, Y, Theta)`` of a base pose given in a view's base frame.

    ``(x, y)`` metres and ``theta`` radians (CCW from that base frame's +x), as the model answers
    them; ``T_world_base_view`` is the view's 4x4 base pose (z-up; only its yaw and xy matter).
    ``Theta`` is wrapped to ``(-pi, pi]``.
    """
    T = np.asarray(T_world_base_view, dtype=np.float64).reshape(4, 4)
    X, Y = T[:2, :2] @ np.array([x, y]) + T[:2, 3]
    yaw = math.atan2(T[1, 0], T[0, 0])
    return float(X), float(Y), wrap_angle(yaw + theta)


def world_pose_to_local(
    T_world_base_view: np.ndarray, X: float, Y: float, Theta: float
) -> tuple[float, float, float]:
    """Inverse of :func:`local_pose_to_world`: a world base pose in the view's base frame."""
    T = np.asarray(T_world_base_view, dtype=np.float64).reshape(4, 4)
    R = T[:2, :2]
    x, y = R.T @ (np.array([X, Y]) - T[:2, 3])
    yaw = math.atan2(T[1, 0], T[0, 0])
    return float(x), float(y), wrap_angle(Theta - yaw)


def base_pose_from_matrix(T_world_base: np.ndarray) -> tuple[float, float, float]:
    """Planar ``(x, y, theta)`` of a z-up base pose; inverse of ``frames.base_pose_to_matrix``."""
    T = np.asarray(T_world_base, dtype=np.float64).reshape(4, 4)
    return float(T[0, 3]), float(T[1, 3]), wrap_angle(math.atan2(T[1, 0], T[0, 0]))


def compose_planar(
    pose: tuple[float, float, float], delta: tuple[float, float, float]
) -> tuple[float, float, float]:
    """``pose (+) delta``: apply a motion given in the pose's own base frame (metres, radians)."""
    T = base_pose_to_matrix(*pose)
    return local_pose_to_world(T, *delta)

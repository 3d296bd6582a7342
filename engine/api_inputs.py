"""Episodes from a user's numpy arrays, checked before any model sees them (the public API's input half).

Why more checks than ``Observation`` makes: arrays from a real robot fail in ways a rendered
episode never does: depth in millimetres, intrinsics of the camera's full resolution on a resized
image, a base pose from odometry in another frame than the camera's tf. Each of these turns into a
confident goal metres off, so :func:`make_episode` refuses them, naming the view, the field, the
numbers and the tolerance (``Tolerances``), instead of letting the pipeline run.

Conventions (DESIGN "Conventions", ``docs/own_robot.md``): world frame z up, metres; base pose
``(x, y, theta)`` with theta CCW from world x (REP-103 base: x forward, y left, z up);
``T_world_cam`` the OpenCV optical frame (x right, y down, z forward) in the world; depth z-depth
along the optical axis, 0 / NaN / inf invalid.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .episode import (
    Episode,
    EpisodeError,
    Observation,
    Task,
    check_image_size,
    check_pose,
    intrinsics_from_doc,
)
from .geometry.camera import CameraIntrinsics
from .geometry.frames import base_pose_to_matrix, invert_pose
from .goal_message import DEFAULT_WORLD_FRAME, Stamp
from .input_limits import MAX_FOCAL_PX, MAX_VIEWS, numeric_array_problem, short_repr
from .robots import UnknownRobotError, get_robot

WHERE = "make_episode"
# Episode.extras keys (kept by save_episode / load_episode, read back by unilm-nav run).
EXTRAS_WORLD_FRAME = "world_frame"
EXTRAS_STAMPS = "stamps"  # one [sec, nanosec] per view, oldest first
# A 16-bit depth image whose median valid value is below this (millimetres) holds metres.
_MIN_PLAUSIBLE_MEDIAN_MM = 50


@dataclass(frozen=True)
class Tolerances:
    """How far input may stray from the robot's model before :func:`make_episode` refuses it.

    ``camera_position_m`` / ``camera_rotation_rad``: ``T_world_cam`` against the camera pose that
    ``base_pose`` and the robot's camera mount (``RobotConfig.camera``) predict; 0.10 m and 0.15 rad
    (8.6 deg) pass calibration error and a few centimetres of base motion between the image and its
    odometry, and refuse a pose in another frame or a wrong mount. ``principal_point_offset``: how
    far ``(cx, cy)`` may sit from the image centre, as a fraction of its width / height; 0.15 passes
    real lenses and refuses intrinsics of another resolution. ``math.inf`` turns a check off.
    """

    camera_position_m: float = 0.10
    camera_rotation_rad: float = 0.15
    principal_point_offset: float = 0.15


@dataclass(frozen=True)
class View:
    """One remembered RGB-D view as the user has it; :func:`make_episode` checks and converts it.

    ``rgb`` H x W x 3 uint8 in RGB order; ``depth`` H x W z-depth, float (metres) or uint16
    (millimetres, 0 invalid); ``intrinsics`` a ``CameraIntrinsics``, a 3x3 ``K`` or a dict with
    ``fx, fy, cx, cy`` (pixels of this image); ``T_world_cam`` 4x4 OpenCV camera pose in the world;
    ``base_pose`` ``(x, y, theta)`` of the base in the world when the image was taken; ``stamp``
    its time, seconds or ``(sec, nanosec)``, optional.
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: Any
    T_world_cam: Any
    base_pose: Sequence[float]
    stamp: Any = None


def _intrinsics(value: Any, width: int, height: int, where: str) -> CameraIntrinsics:
    if isinstance(value, CameraIntrinsics):
        return value
    if isinstance(value, dict):
        return intrinsics_from_doc(
            {"width": width, "height": height, **value},
            WHERE,
            where,
            "fx, fy, cx, cy in pixels (width, height optional)",
        )
    if not isinstance(value, (list, tuple, np.ndarray)):
        raise EpisodeError(
            WHERE,
            where,
            f"must be CameraIntrinsics, a 3x3 K or a dict of fx, fy, cx, cy; got {short_repr(value)}",
        )
    problem = numeric_array_problem(value, (3, 3), MAX_FOCAL_PX)
    if problem:
        raise EpisodeError(WHERE, where, f"K must be a 3x3 matrix of pixel numbers: {problem}")
    K = np.asarray(value, dtype=np.float64)
    if not np.allclose(K[2], [0.0, 0.0, 1.0]) or abs(K[1, 0]) > 1e-9 or abs(K[0, 1]) > 1e-6 * abs(K[0, 0]):
        raise EpisodeError(
            WHERE, where, f"K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew); got {K.tolist()}"
        )
    try:
        return CameraIntrinsics(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), width, height)
    except ValueError as exc:
        raise EpisodeError(WHERE, where, str(exc)) from None


def _check_principal_point(K: CameraIntrinsics, tolerance: float, where: str) -> None:
    du, dv = abs(K.cx - K.width / 2) / K.width, abs(K.cy - K.height / 2) / K.height
    if max(du, dv) > tolerance:
        raise EpisodeError(
            WHERE,
            where,
            f"principal point ({K.cx:.1f}, {K.cy:.1f}) px is {du:.0%} / {dv:.0%} of the image size from the centre of "
            f"the {K.width}x{K.height} image (tolerance {tolerance:.0%}): are these the intrinsics of another "
            "resolution? Scale fx, fy, cx, cy by the resize factor",
        )


def _depth_metres(depth: Any, where: str) -> np.ndarray:
    if not isinstance(depth, np.ndarray) or depth.ndim != 2:
        raise EpisodeError(
            WHERE, where, f"must be an H x W array, got shape {getattr(depth, 'shape', type(depth))}"
        )
    check_image_size(depth.shape, WHERE, where)
    if depth.dtype == np.uint16:
        valid = depth[depth > 0]
        if valid.size and float(np.median(valid)) < _MIN_PLAUSIBLE_MEDIAN_MM:
            raise EpisodeError(
                WHERE,
                where,
                f"uint16 median {float(np.median(valid)):.0f}: uint16 depth is millimetres, "
                "this looks like metres; pass float metres instead",
            )
        return depth.astype(np.float32) / np.float32(1000.0)
    if depth.dtype in (np.float32, np.float64, np.float16):
        return depth.astype(np.float32, copy=False)
    raise EpisodeError(WHERE, where, f"dtype {depth.dtype}: pass float metres or uint16 millimetres")


def _check_mount(obs: Observation, robot, tolerances: Tolerances, where: str) -> None:
    """``T_world_cam`` against ``base_pose`` and the robot's camera mount, the numbers in the refusal."""
    predicted = base_pose_to_matrix(*obs.base_pose) @ robot.T_base_cam()
    offset_base = invert_pose(obs.T_world_base)[:3, :3] @ (obs.T_world_cam[:3, 3] - predicted[:3, 3])
    distance = float(np.linalg.norm(offset_base))
    cos_angle = (np.trace(predicted[:3, :3].T @ obs.T_world_cam[:3, :3]) - 1.0) / 2.0
    angle = float(math.acos(min(1.0, max(-1.0, cos_angle))))
    if distance > tolerances.camera_position_m or angle > tolerances.camera_rotation_rad:
        x, y, z = (float(v) for v in offset_base)
        raise EpisodeError(
            WHERE,
            where,
            f"T_world_cam is {distance:.3f} m (base frame x {x:+.3f}, y {y:+.3f}, z {z:+.3f}) and {angle:.3f} rad from "
            f"where base_pose ({', '.join(f'{v:.3f}' for v in obs.base_pose)}) and {robot.name}'s camera mount put the "
            f"camera (tolerance {tolerances.camera_position_m} m, {tolerances.camera_rotation_rad} rad): are base_pose "
            "and T_world_cam in the same world frame, the camera pose OpenCV optical, the robot the right one? "
            "(Tolerances(...) to widen)",
        )


def _view(view: Any, robot, tolerances: Tolerances, where: str) -> Observation:
    if not isinstance(view, View):
        raise EpisodeError(WHERE, where, f"must be a View, got {type(view).__name__}")
    rgb = view.rgb
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
        extra = (
            " (RGBA: drop the alpha channel)"
            if isinstance(rgb, np.ndarray) and rgb.ndim == 3 and rgb.shape[2] == 4
            else ""
        )
        raise EpisodeError(
            WHERE, f"{where}.rgb", f"must be H x W x 3, got shape {getattr(rgb, 'shape', type(rgb))}{extra}"
        )
    if rgb.dtype != np.uint8:
        raise EpisodeError(WHERE, f"{where}.rgb", f"must be uint8 (0-255), got dtype {rgb.dtype}")
    check_image_size(rgb.shape, WHERE, f"{where}.rgb")
    height, width = rgb.shape[:2]
    depth = _depth_metres(view.depth, f"{where}.depth")
    intrinsics = _intrinsics(view.intrinsics, width, height, f"{where}.intrinsics")
    _check_principal_point(intrinsics, tolerances.principal_point_offset, f"{where}.intrinsics")
    check_pose(view.T_world_cam, WHERE, f"{where}.T_world_cam")
    try:
        obs = Observation(
            rgb, depth, intrinsics, np.asarray(view.T_world_cam, dtype=np.float64), view.base_pose
        )
    except EpisodeError as exc:  # Observation names only its own field: put the view in front
        raise EpisodeError(WHERE, f"{where}.{exc.field}", exc.problem) from None
    _check_mount(obs, robot, tolerances, f"{where}.T_world_cam")
    return obs


def _stamps(views: Sequence[View]) -> list[Stamp] | None:
    given = [view.stamp is not None for view in views]
    if not any(given):
        return None
    if not all(given):
        raise EpisodeError(
            WHERE, "views[].stamp", f"give every view a stamp or none; view {given.index(False)} has none"
        )
    stamps = []
    for k, view in enumerate(views):
        try:
            stamps.append(Stamp.coerce(view.stamp))
        except ValueError as exc:
            raise EpisodeError(WHERE, f"views[{k}].stamp", str(exc)) from None
        if k and (stamps[k].sec, stamps[k].nanosec) < (stamps[k - 1].sec, stamps[k - 1].nanosec):
            raise EpisodeError(
                WHERE,
                f"views[{k}].stamp",
                f"{stamps[k]} s is before view {k - 1}'s {stamps[k - 1]} s; views go oldest first",
            )
    return stamps


def make_episode(
    task: Task,
    robot: str,
    views: Sequence[View],
    *,
    world_frame: str = DEFAULT_WORLD_FRAME,
    episode_id: str = "",
    tolerances: Tolerances = Tolerances(),
) -> Episode:
    """An ``Episode`` from K views, oldest first, every array checked; ``EpisodeError`` names what is wrong.

    ``world_frame`` is the frame name the goal is sent in (nav2's global frame, usually ``map``);
    it and the stamps ride in ``Episode.extras`` so a saved episode keeps them.
    """
    if not isinstance(task, Task):
        raise EpisodeError(WHERE, "task", f"must be a Task(kind, object_name, receptacle_name), got {task!r}")
    try:
        robot_config = get_robot(robot)
    except UnknownRobotError as exc:
        raise EpisodeError(WHERE, "robot", str(exc)) from None
    if not isinstance(world_frame, str) or not world_frame.strip() or world_frame.startswith("/"):
        raise EpisodeError(
            WHERE,
            "world_frame",
            f"must be a tf frame name such as 'map' (no leading '/'), got {world_frame!r}",
        )
    views = list(views) if isinstance(views, (list, tuple)) else views
    if not isinstance(views, list) or not views:
        raise EpisodeError(
            WHERE, "views", f"must be a non-empty list of View, oldest first; got {views!r:.80}"
        )
    if len(views) > MAX_VIEWS:
        raise EpisodeError(WHERE, "views", f"{len(views)} views, over the limit of {MAX_VIEWS}")
    observations = tuple(_view(view, robot_config, tolerances, f"views[{k}]") for k, view in enumerate(views))
    extras: dict = {EXTRAS_WORLD_FRAME: world_frame}
    stamps = _stamps(views)
    if stamps is not None:
        extras[EXTRAS_STAMPS] = [[s.sec, s.nanosec] for s in stamps]
    return Episode(task=task, robot=robot, observations=observations, episode_id=episode_id, extras=extras)


@dataclass(frozen=True)
class GoalHeader:
    """The goal's frame name and stamp for one episode (the newest view's stamp, or none)."""

    world_frame: str = DEFAULT_WORLD_FRAME
    stamp: Stamp | None = field(default=None)


def goal_header(episode: Episode) -> GoalHeader:
    """Read ``world_frame`` and the newest stamp from ``episode.extras`` (also a hand-written episode.json's)."""
    extras = episode.extras or {}
    frame = extras.get(EXTRAS_WORLD_FRAME, DEFAULT_WORLD_FRAME)
    where = f"episode {episode.episode_id!r} extras"
    if not isinstance(frame, str) or not frame.strip():
        raise EpisodeError(where, EXTRAS_WORLD_FRAME, f"must be a frame name such as 'map', got {frame!r}")
    stamps = extras.get(EXTRAS_STAMPS)
    if stamps is None:
        return GoalHeader(frame, None)
    if not isinstance(stamps, list) or len(stamps) != episode.num_views:
        raise EpisodeError(
            where,
            EXTRAS_STAMPS,
            f"must list one [sec, nanosec] per view ({episode.num_views}), got {stamps!r}",
        )
    try:
        return GoalHeader(frame, Stamp.coerce(stamps[-1]))
    except (TypeError, ValueError) as exc:
        raise EpisodeError(where, f"{EXTRAS_STAMPS}[-1]", str(exc)) from None

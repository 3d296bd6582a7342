"""Lifting an affordance pixel to 3D: pixel + depth -> camera frame -> base or world frame.

The pipeline grounds a pixel ``(u, v)`` in the selected view and needs the point in that view's
robot base frame (REP-103: x forward, y left, z up, origin on the floor under the base centre),
because every local pose the model reasons about is in that frame. All distances are metres.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from .camera import CameraIntrinsics, unproject_pixel
from .depth import DepthSample, measure_depth
from .frames import invert_pose, transform_point


@dataclass(frozen=True, eq=False)
class LiftedPixel:
    """A lifted point (metres, shape (3,)) and the depth sample it came from (``None`` when a known
    z-depth was given): the pipeline records the sample, so a result says how far the depth
    window had to widen to find the surface."""

    point: np.ndarray
    depth: DepthSample | None


def _sample(
    depth: np.ndarray | float, u: float, v: float, intrinsics: CameraIntrinsics, window: int, max_window: int
) -> tuple[float, DepthSample | None]:
    """A scalar z-depth is used as is; a depth image (checked against the intrinsics) is sampled
    robustly around the pixel (:func:`~.depth.measure_depth`, which may raise
    ``DepthUnavailableError``)."""
    if isinstance(depth, numbers.Real):
        return float(depth), None
    shape = np.shape(depth)
    if shape != (intrinsics.height, intrinsics.width):
        raise ValueError(
            f"depth image is {shape} (H, W) but the intrinsics describe a "
            f"{intrinsics.width}x{intrinsics.height} (W x H) image; lift with the view's own intrinsics"
        )
    sample = measure_depth(np.asarray(depth), u, v, window=window, max_window=max_window)
    return sample.depth_m, sample


def lift_pixel_to_camera(
    u: float,
    v: float,
    depth: np.ndarray | float,
    intrinsics: CameraIntrinsics,
    window: int = 5,
    max_window: int = 41,
) -> np.ndarray:
    """3D point (metres, OpenCV camera frame) at continuous pixel ``(u, v)``.

    ``depth`` is either the view's ``H x W`` z-depth image in metres (sampled with
    :func:`~.depth.measure_depth`, which may raise ``DepthUnavailableError``) or a known z-depth.
    """
    z, _ = _sample(depth, u, v, intrinsics, window, max_window)
    return unproject_pixel(u, v, z, intrinsics)


def lift_pixel_to_base_frame(
    u: float,
    v: float,
    depth: np.ndarray | float,
    intrinsics: CameraIntrinsics,
    T_base_cam: np.ndarray,
    window: int = 5,
    max_window: int = 41,
) -> np.ndarray:
    """3D point (metres) in the view's robot base frame seen at continuous pixel ``(u, v)``.

    ``T_base_cam`` is the OpenCV camera pose in that base frame (4x4); for an episode view it is
    ``inv(T_world_base) @ T_world_cam``. Returns a float64 array of shape (3,).
    """
    return lift_pixel_to_base_frame_with_depth(u, v, depth, intrinsics, T_base_cam, window, max_window).point


def lift_pixel_to_base_frame_with_depth(
    u: float,
    v: float,
    depth: np.ndarray | float,
    intrinsics: CameraIntrinsics,
    T_base_cam: np.ndarray,
    window: int = 5,
    max_window: int = 41,
) -> LiftedPixel:
    """:func:`lift_pixel_to_base_frame` with the depth sample it used (window, valid pixels)."""
    z, sample = _sample(depth, u, v, intrinsics, window, max_window)
    return LiftedPixel(transform_point(T_base_cam, unproject_pixel(u, v, z, intrinsics)), sample)


def lift_pixel_to_world(
    u: float,
    v: float,
    depth: np.ndarray | float,
    intrinsics: CameraIntrinsics,
    T_world_cam: np.ndarray,
    window: int = 5,
    max_window: int = 41,
) -> np.ndarray:
    """3D point (metres, world frame) seen at continuous pixel ``(u, v)``; see :func:`lift_pixel_to_base_frame`."""
    p_cam = lift_pixel_to_camera(u, v, depth, intrinsics, window, max_window)
    return transform_point(T_world_cam, p_cam)


def world_to_base(T_world_base: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    """A world point (metres) expressed in the base frame whose pose is ``T_world_base``."""
    return transform_point(invert_pose(T_world_base), p_world)


def base_to_world(T_world_base: np.ndarray, p_base: np.ndarray) -> np.ndarray:
    """A base-frame point (metres) expressed in the world frame."""
    return transform_point(T_world_base, p_base)


def camera_in_base(T_world_base: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    """``T_base_cam`` of a view from its world poses: ``inv(T_world_base) @ T_world_cam``."""
    return invert_pose(T_world_base) @ np.asarray(T_world_cam, dtype=np.float64).reshape(4, 4)

"""Chosen bag frames to the public API's ``View``: pixels, intrinsics and poses, each convention converted once.

- The camera's frame is the RGB header's ``frame_id``, an *optical* frame (REP-103's ``*_optical_frame``:
  x right, y down, z forward), which is the OpenCV frame ``Episode.T_world_cam`` is in, so
  ``T_world_cam = lookup(world, camera_frame, stamp)`` needs no axis change. A ``camera_link`` (x
  forward) passed as ``--camera-frame`` is refused by ``make_episode``'s camera-mount check, 90° off.
- ``base_pose`` is x, y and the yaw of ``lookup(world, base_frame, stamp)`` (REP-103 base: x forward,
  y left, z up), the yaw ``atan2(R[1, 0], R[0, 0])``.
- ``CameraInfo.K`` (``P`` for a rectified ``*rect*`` topic) is in OpenCV's pixel convention, the top-left
  pixel's centre at ``(0, 0)``; ours puts it at ``(0.5, 0.5)`` (``geometry/camera.py``), so ``cx, cy``
  gain ``ROS_PIXEL_CENTRE_OFFSET``. Lens distortion is not undone: a non-zero ``D`` is a warning.
- Depth must be registered to the colour image (RealSense's ``aligned_depth_to_color``): same size, and
  its frame the colour optical frame or one tf puts on it within 1 mm and 1 mrad.
- Every pose is taken at the RGB frame's ``header.stamp`` (the exposure, not the bag's receive time).
"""

from __future__ import annotations

import math

import numpy as np

from ..api_inputs import View
from ..geometry.camera import CameraIntrinsics
from .bag_reader import BagContents
from .defaults import DEFAULT_WORLD_FRAMES
from .errors import BagTopicError, CameraInfoError, TfLookupError
from .images import decode_depth, decode_rgb
from .tf_tree import NANOSECONDS

ROS_PIXEL_CENTRE_OFFSET = 0.5
_REGISTERED_M, _REGISTERED_RAD = 1e-3, 1e-3


def camera_info_field(msg, name: str) -> np.ndarray:
    """``k``, ``p``, ``d`` of a ROS 2 ``CameraInfo``, or ``K``, ``P``, ``D`` of a ROS 1 one, as float64."""
    return np.asarray(
        getattr(msg, name) if hasattr(msg, name) else getattr(msg, name.upper()), dtype=np.float64
    )


def intrinsics_from_camera_info(
    msg, width: int, height: int, bag, topic: str, rectified: bool
) -> CameraIntrinsics:
    """``CameraIntrinsics`` of a ``CameraInfo`` (``K``, or ``P`` for a rectified image), checked against the image."""
    if (int(msg.width), int(msg.height)) != (width, height):
        raise CameraInfoError(
            bag,
            topic,
            f"is for a {msg.width}x{msg.height} image but the images are "
            f"{width}x{height} (W x H): camera info of another resolution or binning",
        )
    P, K = camera_info_field(msg, "p"), camera_info_field(msg, "k")
    fx, fy, cx, cy = (P[0], P[5], P[2], P[6]) if rectified else (K[0], K[4], K[2], K[5])
    if not (np.isfinite([fx, fy, cx, cy]).all() and fx > 0 and fy > 0):
        raise CameraInfoError(
            bag, topic, f"has no focal length (K = {K.tolist()}): the camera is not calibrated"
        )
    return CameraIntrinsics(
        float(fx),
        float(fy),
        float(cx) + ROS_PIXEL_CENTRE_OFFSET,
        float(cy) + ROS_PIXEL_CENTRE_OFFSET,
        width,
        height,
    )


def base_pose_from_matrix(T_world_base: np.ndarray) -> tuple[float, float, float]:
    """``(x, y, theta)`` of a base pose: its position's x, y and its yaw (radians CCW from world x)."""
    return (
        float(T_world_base[0, 3]),
        float(T_world_base[1, 3]),
        math.atan2(T_world_base[1, 0], T_world_base[0, 0]),
    )


def world_frame_of(contents: BagContents, asked: str | None) -> str:
    if asked:
        return asked.lstrip("/")
    for name in DEFAULT_WORLD_FRAMES:
        if contents.tf.has_frame(name):
            return name
    raise TfLookupError(
        contents.path,
        "--world-frame",
        f"the tf tree has neither {' nor '.join(DEFAULT_WORLD_FRAMES)}; "
        f"name one of its frames: {', '.join(contents.tf.frames) or 'none'}",
    )


def _nearest_camera_info(contents: BagContents, topic: str, stamp_ns: int):
    messages = contents.camera_infos[topic]
    if not messages:
        raise CameraInfoError(contents.path, topic, "holds no sensor_msgs/CameraInfo message")
    return min(messages, key=lambda m: abs(m[0] - stamp_ns))[1]


def _check_registered(
    contents: BagContents, depth_topic: str, depth_frame: str, rgb_frame: str, stamp_ns: int
) -> None:
    T = contents.tf.lookup(rgb_frame, depth_frame, stamp_ns)
    offset = float(np.linalg.norm(T[:3, 3]))
    angle = math.acos(min(1.0, max(-1.0, (np.trace(T[:3, :3]) - 1.0) / 2.0)))
    if offset > _REGISTERED_M or angle > _REGISTERED_RAD:
        raise BagTopicError(
            contents.path,
            depth_topic,
            f"is in frame {depth_frame!r}, {offset:.3f} m and {angle:.3f} rad from the RGB frame "
            f"{rgb_frame!r}: depth not registered to the colour image; record the aligned depth "
            "(RealSense: /camera/aligned_depth_to_color/image_raw, depth_image_proc's register)",
        )


def views_from_frames(cfg, contents: BagContents, chosen, images, info_topic: str):
    """``(views, world_frame, camera_frame, warnings)`` for the chosen ``(rgb, depth)`` headers and messages."""
    bag, tf = contents.path, contents.tf
    world_frame = world_frame_of(contents, cfg.world_frame)
    warnings: list[str] = []
    views, camera_frame = [], ""
    for (rgb_header, depth_header), (rgb_msg, depth_msg) in zip(chosen, images):
        stamp = rgb_header.stamp_ns
        rgb = decode_rgb(rgb_msg, rgb_header.msgtype, str(bag), cfg.rgb_topic)
        depth = decode_depth(depth_msg, depth_header.msgtype, str(bag), cfg.depth_topic)
        height, width = rgb.shape[:2]
        if depth.shape != (height, width):
            raise BagTopicError(
                bag,
                cfg.depth_topic,
                f"images are {depth.shape[1]}x{depth.shape[0]} but the RGB "
                f"images are {width}x{height} (W x H): depth not registered to "
                "the colour image; record the aligned depth topic",
            )
        camera_frame = (cfg.camera_frame or rgb_header.frame_id).lstrip("/")
        if not camera_frame:
            raise TfLookupError(
                bag,
                cfg.rgb_topic,
                "header.frame_id is empty: name the camera's optical frame with --camera-frame",
            )
        if depth_header.frame_id and rgb_header.frame_id and depth_header.frame_id != rgb_header.frame_id:
            _check_registered(contents, cfg.depth_topic, depth_header.frame_id, rgb_header.frame_id, stamp)
        info = _nearest_camera_info(contents, info_topic, stamp)
        intrinsics = intrinsics_from_camera_info(
            info, width, height, bag, info_topic, "rect" in cfg.rgb_topic
        )
        distortion = camera_info_field(info, "d")
        if (
            "rect" not in cfg.rgb_topic
            and distortion.size
            and np.abs(distortion).max() > 1e-6
            and not warnings
        ):
            warnings.append(
                f"{info_topic}: distortion {info.distortion_model} D = {np.round(distortion, 4).tolist()} "
                "is not undone; record a rectified (image_rect) topic for exact geometry"
            )
        T_world_cam = tf.lookup(world_frame, camera_frame, stamp)
        base_pose = base_pose_from_matrix(tf.lookup(world_frame, cfg.base_frame, stamp))
        views.append(View(rgb, depth, intrinsics, T_world_cam, base_pose, stamp=divmod(stamp, NANOSECONDS)))
    if "optical" not in camera_frame:
        warnings.append(
            f"camera frame {camera_frame!r} is not named *_optical_frame: T_world_cam must be the "
            "optical frame (x right, y down, z forward)"
        )
    return views, world_frame, camera_frame, tuple(warnings)

"""Geometry: named frames, one function per conversion, units in docstrings.

- ``frames``: 4x4 poses, the MuJoCo <-> OpenCV camera conversion (the only one), rigidity checks.
- ``camera``: ``CameraIntrinsics``, ``project_point``, ``unproject_pixel`` (pixel convention).
- ``depth``: ``sample_depth`` / ``measure_depth`` (robust median of the pixel's own surface, and
  how far its window widened) and ``DepthUnavailableError`` (with the subclasses that say why).
- ``depth_holes``: which invalid-depth regions are holes in one surface, and the plane that fills them.
- ``lifting``: pixel + depth -> camera / base / world points; ``world_to_base``.
- ``planar``: ``wrap_angle``, ``heading_to_face``, local <-> world base poses.
- ``occupancy``: ``OccupancyGrid`` (the one floor grid type), vectorised footprint checks and
  ``clearance_map`` (metres to the nearest obstacle, for the planner's disc).
- ``serial_arm``: a revolute chain as data, its URDF and numpy FK.
- ``ik``: ``solve_position_ik`` (not re-exported here: it lazily imports Pinocchio and takes a
  ``RobotConfig``; import it from ``unilm_nav.engine.geometry.ik``).
"""

from .camera import CameraIntrinsics, project_point, unproject_pixel
from .depth import (
    DepthDiscontinuityError,
    DepthSample,
    DepthUnavailableError,
    InvalidDepthRegionError,
    measure_depth,
    sample_depth,
    valid_depth_mask,
)
from .frames import (
    base_pose_to_matrix,
    invert_pose,
    mujoco_camera_pose_from_opencv,
    mujoco_camera_rotation_to_opencv,
    opencv_camera_rotation_to_mujoco,
    opencv_pose_from_mujoco_camera,
    optical_rotation,
    pose_matrix,
    rigid_transform_problem,
    transform_point,
)
from .lifting import (
    LiftedPixel,
    base_to_world,
    camera_in_base,
    lift_pixel_to_base_frame,
    lift_pixel_to_base_frame_with_depth,
    lift_pixel_to_camera,
    lift_pixel_to_world,
    world_to_base,
)
from .occupancy import OccupancyGrid, footprints_collide
from .planar import (
    base_pose_from_matrix,
    compose_planar,
    heading_to_face,
    local_pose_to_world,
    world_pose_to_local,
    wrap_angle,
)

__all__ = [
    "CameraIntrinsics",
    "DepthDiscontinuityError",
    "DepthSample",
    "DepthUnavailableError",
    "InvalidDepthRegionError",
    "LiftedPixel",
    "OccupancyGrid",
    "base_pose_from_matrix",
    "base_pose_to_matrix",
    "base_to_world",
    "camera_in_base",
    "compose_planar",
    "footprints_collide",
    "heading_to_face",
    "invert_pose",
    "lift_pixel_to_base_frame",
    "lift_pixel_to_base_frame_with_depth",
    "lift_pixel_to_camera",
    "lift_pixel_to_world",
    "local_pose_to_world",
    "measure_depth",
    "mujoco_camera_pose_from_opencv",
    "mujoco_camera_rotation_to_opencv",
    "opencv_camera_rotation_to_mujoco",
    "opencv_pose_from_mujoco_camera",
    "optical_rotation",
    "pose_matrix",
    "project_point",
    "rigid_transform_problem",
    "sample_depth",
    "transform_point",
    "unproject_pixel",
    "valid_depth_mask",
    "world_pose_to_local",
    "world_to_base",
    "wrap_angle",
]

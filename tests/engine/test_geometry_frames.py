"""Frames: the MuJoCo <-> OpenCV camera conversion (tested here and only here), poses, rigidity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from unilm_nav.engine.geometry import frames
from unilm_nav.engine.geometry.frames import (
    base_pose_to_matrix,
    invert_pose,
    mujoco_camera_pose_from_opencv,
    mujoco_camera_rotation_to_opencv,
    opencv_camera_rotation_to_mujoco,
    opencv_pose_from_mujoco_camera,
    optical_rotation,
    pose_matrix,
    rigid_transform_problem,
    rotation_to_quaternion_wxyz,
    transform_point,
)

# --- the one MuJoCo <-> OpenCV conversion -------------------------------------------------------


def test_mujoco_camera_with_identity_rotation_looks_down_world_minus_z():
    """A MuJoCo camera at identity looks along world -z with its image-up along world +y."""
    R_cv = mujoco_camera_rotation_to_opencv(np.eye(3))
    np.testing.assert_array_equal(R_cv[:, 0], [1, 0, 0])  # image right = world +x
    np.testing.assert_array_equal(R_cv[:, 1], [0, -1, 0])  # image down = world -y (MuJoCo up = +y)
    np.testing.assert_array_equal(R_cv[:, 2], [0, 0, -1])  # optical axis = MuJoCo -z


def test_point_in_front_of_mujoco_camera_has_positive_opencv_depth():
    R_mj = optical_rotation(0.3, -0.4) @ np.diag([1.0, -1.0, -1.0])  # some MuJoCo camera
    R_cv = mujoco_camera_rotation_to_opencv(R_mj)
    ahead_world = R_mj @ np.array([0.0, 0.0, -2.0])  # 2 m along MuJoCo's viewing direction (-z)
    p_cv = R_cv.T @ ahead_world
    np.testing.assert_allclose(p_cv, [0.0, 0.0, 2.0], atol=1e-12)
    above_world = R_mj @ np.array([0.0, 1.0, -2.0])  # MuJoCo +y is image up
    assert (R_cv.T @ above_world)[1] < 0  # OpenCV y points down: "up" is negative


@given(st.floats(-math.pi, math.pi), st.floats(-1.5, 1.5))
def test_conversion_round_trips_and_stays_a_rotation(yaw, tilt):
    R_cv = optical_rotation(yaw, tilt)
    R_mj = opencv_camera_rotation_to_mujoco(R_cv)
    np.testing.assert_allclose(mujoco_camera_rotation_to_opencv(R_mj), R_cv, atol=1e-12)
    assert math.isclose(np.linalg.det(R_mj), 1.0, abs_tol=1e-9)


def test_mujoco_pose_helpers_round_trip_through_a_quaternion():
    T = pose_matrix(optical_rotation(2.0, -0.6), (1.0, -2.0, 1.3))
    pos, quat = mujoco_camera_pose_from_opencv(T)
    w, x, y, z = quat
    R_mj = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    np.testing.assert_allclose(opencv_pose_from_mujoco_camera(pos, R_mj.reshape(9)), T, atol=1e-12)


# --- camera orientation from pan / tilt ----------------------------------------------------------


def test_optical_rotation_forward_level_camera():
    R = optical_rotation(0.0, 0.0)
    np.testing.assert_allclose(R[:, 2], [1, 0, 0], atol=1e-12)  # looks along +x
    np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-12)  # image right = base right (-y)
    np.testing.assert_allclose(R[:, 1], [0, 0, -1], atol=1e-12)  # image down = -z


def test_negative_tilt_looks_down_and_yaw_turns_left():
    R = optical_rotation(0.0, -math.pi / 6)
    np.testing.assert_allclose(R[:, 2], [math.cos(math.pi / 6), 0, -0.5], atol=1e-12)
    assert abs(R[2, 0]) < 1e-12  # no roll: image rows stay horizontal
    np.testing.assert_allclose(optical_rotation(math.pi / 2, 0.0)[:, 2], [0, 1, 0], atol=1e-12)


# --- poses and rigidity ---------------------------------------------------------------------------


@settings(max_examples=50)
@given(
    st.floats(-math.pi, math.pi),
    st.floats(-1.4, 1.4),
    st.lists(st.floats(-10, 10), min_size=3, max_size=3),
)
def test_invert_pose_and_transform_point(yaw, tilt, t):
    T = pose_matrix(optical_rotation(yaw, tilt), t)
    np.testing.assert_allclose(invert_pose(T) @ T, np.eye(4), atol=1e-9)
    points = np.array([[0.1, 0.2, 0.3], [-1.0, 2.0, 5.0]])
    back = transform_point(invert_pose(T), transform_point(T, points))
    np.testing.assert_allclose(back, points, atol=1e-9)
    assert rotation_to_quaternion_wxyz(T[:3, :3])[0] >= 0


def test_base_pose_to_matrix_exact():
    T = base_pose_to_matrix(1.0, 2.0, math.pi / 2)
    np.testing.assert_allclose(transform_point(T, [1.0, 0.0, 0.5]), [1.0, 3.0, 0.5], atol=1e-12)


@pytest.mark.parametrize(
    "T, expected",
    [
        (np.eye(4), None),
        (np.eye(3), "shape"),
        (np.full((4, 4), np.nan), "NaN"),
        (np.diag([2.0, 1.0, 1.0, 1.0]), "orthonormal"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "reflection"),
        (np.vstack([np.eye(4)[:3], [0.0, 0.0, 1.0, 1.0]]), "last row"),
        ("not a matrix", "not numeric"),
    ],
)
def test_rigid_transform_problem(T, expected):
    problem = rigid_transform_problem(T)
    if expected is None:
        assert problem is None
    else:
        assert problem is not None and expected in problem


def test_frames_keeps_its_original_api():
    for name in (
        "mujoco_camera_rotation_to_opencv",
        "opencv_camera_rotation_to_mujoco",
        "pose_matrix",
        "base_pose_to_matrix",
    ):
        assert callable(getattr(frames, name))

"""The tf tree: composition along a path, interpolation between samples as tf2 does, and its refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from unilm_nav.engine.geometry.frames import base_pose_to_matrix, invert_pose, rotation_to_quaternion_wxyz
from unilm_nav.engine.robot_logs.errors import TfLookupError
from unilm_nav.engine.robot_logs.tf_tree import TfTree, quaternion_xyzw_to_rotation, slerp

NS = 1_000_000_000


def _xyzw(T: np.ndarray) -> tuple[float, float, float, float]:
    w, x, y, z = rotation_to_quaternion_wxyz(T[:3, :3])
    return x, y, z, w


def _add(tree: TfTree, parent: str, child: str, stamp_ns: int, T: np.ndarray, static: bool = False) -> None:
    tree.add(parent, child, stamp_ns, T[:3, 3], _xyzw(T), static=static)


def _driving(t_s: float) -> np.ndarray:
    """A base driving at 0.5 m/s along a line while turning at 0.4 rad/s: lerp + slerp reproduce it exactly."""
    T = base_pose_to_matrix(1.0 + 0.5 * t_s, -2.0 + 0.25 * t_s, 0.3 + 0.4 * t_s)
    return T


def _mount() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quaternion_xyzw_to_rotation(np.array([-0.5, 0.5, -0.5, 0.5]))  # camera_link -> optical
    T[:3, 3] = (0.05, -0.02, 1.2)
    return T


def _tree(**kwargs) -> TfTree:
    tree = TfTree("test.bag", **kwargs)
    for i in range(11):  # odom -> base_link at 10 Hz, stamps 100 ms apart
        _add(tree, "odom", "base_link", 5 * NS + i * NS // 10, _driving(i / 10))
    _add(tree, "/base_link", "camera_optical", 0, _mount(), static=True)  # ROS 1's leading slash dropped
    return tree


def test_a_lookup_between_samples_interpolates_the_motion_and_composes_the_static_mount():
    tree = _tree()
    for t in (0.0, 0.137, 0.5, 0.9999, 1.0):
        stamp = 5 * NS + round(t * NS)
        want = _driving(t) @ _mount()
        assert np.abs(tree.lookup("odom", "camera_optical", stamp) - want).max() < 1e-12
        assert np.abs(tree.lookup("camera_optical", "odom", stamp) - invert_pose(want)).max() < 1e-12
    assert np.allclose(tree.lookup("base_link", "camera_optical", 0), _mount())
    assert np.allclose(tree.lookup("odom", "odom", 0), np.eye(4))


def test_siblings_compose_through_their_common_parent():
    tree = _tree()
    _add(tree, "base_link", "lidar", 0, base_pose_to_matrix(0.2, 0.0, math.pi), static=True)
    got = tree.lookup("lidar", "camera_optical", 5 * NS)
    assert np.abs(got - invert_pose(base_pose_to_matrix(0.2, 0.0, math.pi)) @ _mount()).max() < 1e-12


def test_the_nearest_sample_serves_a_stamp_just_outside_the_samples_and_no_further():
    tree = _tree(nearest_tolerance_ns=NS // 10)
    after = 6 * NS + NS // 20  # 50 ms after the last sample
    assert np.allclose(tree.lookup("odom", "base_link", after), _driving(1.0))
    assert np.allclose(tree.lookup("odom", "base_link", 5 * NS - NS // 20), _driving(0.0))
    with pytest.raises(
        TfLookupError,
        match=r"tf odom -> base_link .* no sample within 0.1 s of stamp 6\.300000000; "
        r"its 11 samples span 5\.000000000 to 6\.000000000",
    ):
        tree.lookup("odom", "camera_optical", 6 * NS + 3 * NS // 10)


def test_a_gap_in_the_samples_is_not_bridged():
    tree = TfTree("test.bag", max_gap_ns=NS // 2)
    _add(tree, "odom", "base_link", 0, _driving(0))
    _add(tree, "odom", "base_link", 2 * NS, _driving(2))
    with pytest.raises(TfLookupError, match="has a gap of 2.000 s around stamp 1.000000000"):
        tree.lookup("odom", "base_link", NS)


def test_unknown_frames_disconnected_trees_and_two_parents_are_refused():
    tree = _tree()
    with pytest.raises(
        TfLookupError,
        match=r"frame 'map': is in no transform .* frames there: base_link, "
        r"camera_optical, odom",
    ):
        tree.lookup("map", "base_link", 5 * NS)
    _add(tree, "map", "marker", 0, np.eye(4), static=True)
    with pytest.raises(
        TfLookupError, match="no path: 'marker' hangs under 'map' and 'base_link' under 'odom'"
    ):
        tree.lookup("marker", "base_link", 5 * NS)
    with pytest.raises(TfLookupError, match="frame 'base_link' has two parents, 'odom' and 'map'"):
        _add(tree, "map", "base_link", 5 * NS, np.eye(4))


def test_a_republished_static_transform_replaces_the_old_one():
    tree = _tree()
    moved = _mount()
    moved[2, 3] = 1.5
    _add(tree, "base_link", "camera_optical", 0, moved, static=True)
    assert np.allclose(tree.lookup("base_link", "camera_optical", 7 * NS), moved)


def test_slerp_takes_the_short_arc_whatever_the_quaternions_sign():
    q0 = np.array([0.0, 0.0, math.sin(0.1), math.cos(0.1)])  # yaw 0.2
    q1 = np.array([0.0, 0.0, math.sin(0.3), math.cos(0.3)])  # yaw 0.6
    for other in (q1, -q1):
        R = quaternion_xyzw_to_rotation(slerp(q0, other, 0.25))
        assert math.atan2(R[1, 0], R[0, 0]) == pytest.approx(0.3, abs=1e-12)

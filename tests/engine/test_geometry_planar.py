"""Headings and local <-> world base poses, with exact numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from unilm_nav.engine.geometry import (
    base_pose_from_matrix,
    base_pose_to_matrix,
    compose_planar,
    heading_to_face,
    local_pose_to_world,
    world_pose_to_local,
    wrap_angle,
)

PI = math.pi


@pytest.mark.parametrize(
    "angle, expected",
    [
        (0.0, 0.0),
        (PI, PI),
        (-PI, PI),
        (3 * PI, PI),
        (0.5 + 2 * PI, 0.5),
        (-1.5 * PI, 0.5 * PI),
        (1.5 * PI, -0.5 * PI),
    ],
)
def test_wrap_angle_exact(angle, expected):
    assert wrap_angle(angle) == pytest.approx(expected, abs=1e-12)


@given(st.floats(-1e3, 1e3))
def test_wrap_angle_range_and_equivalence(angle):
    w = wrap_angle(angle)
    assert -PI < w <= PI
    assert math.isclose(math.cos(w), math.cos(angle), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(angle), abs_tol=1e-9)


def test_heading_forward_arm_faces_the_target_head_on():
    assert heading_to_face((0.0, 0.0), (1.0, 0.0), 0.0) == 0.0
    assert heading_to_face((1.0, 1.0), (1.0, 3.0), 0.0) == pytest.approx(PI / 2)
    assert heading_to_face((0.0, 0.0), (-1.0, 0.0), 0.0) == pytest.approx(PI)


def test_heading_side_arm_puts_the_target_on_the_right():
    """Stretch (arm along base -y, mount -pi/2): yaw = bearing + pi/2."""
    # Target due east: the robot faces north (yaw pi/2) so that its right side points east.
    assert heading_to_face((0.0, 0.0), (2.0, 0.0), -PI / 2) == pytest.approx(PI / 2)
    # Target due north: the robot faces west (yaw pi).
    assert heading_to_face((1.0, 1.0), (1.0, 2.0), -PI / 2) == pytest.approx(PI)
    # Target due west: faces south (-pi/2).
    assert heading_to_face((0.0, 0.0), (-1.0, 0.0), -PI / 2) == pytest.approx(-PI / 2)


@given(
    st.floats(-5, 5),
    st.floats(-5, 5),
    st.floats(-5, 5),
    st.floats(-5, 5),
    st.floats(-PI, PI),
)
def test_heading_points_the_manipulation_direction_at_the_target(px, py, tx, ty, mount):
    if math.hypot(tx - px, ty - py) < 1e-3:
        return
    theta = heading_to_face((px, py), (tx, ty), mount)
    direction = np.array([math.cos(theta + mount), math.sin(theta + mount)])
    to_target = np.array([tx - px, ty - py]) / math.hypot(tx - px, ty - py)
    np.testing.assert_allclose(direction, to_target, atol=1e-9)


def test_heading_rejects_coincident_points():
    with pytest.raises(ValueError, match="coincides"):
        heading_to_face((1.0, 1.0), (1.0, 1.0), 0.0)


def test_local_pose_to_world_exact():
    view = base_pose_to_matrix(1.0, 2.0, PI / 2)  # the view's base: at (1, 2) facing north
    assert local_pose_to_world(view, 1.0, 0.0, 0.0) == pytest.approx((1.0, 3.0, PI / 2))
    assert local_pose_to_world(view, 0.0, 1.0, PI / 2) == pytest.approx((0.0, 2.0, PI))
    assert local_pose_to_world(view, 0.5, -0.5, -PI) == pytest.approx((1.5, 2.5, -PI / 2))
    identity = base_pose_to_matrix(0.0, 0.0, 0.0)
    assert local_pose_to_world(identity, 0.3, -0.2, 0.1) == pytest.approx((0.3, -0.2, 0.1))


@given(
    st.floats(-10, 10),
    st.floats(-10, 10),
    st.floats(-PI, PI),
    st.floats(-3, 3),
    st.floats(-3, 3),
    st.floats(-PI, PI),
)
def test_local_world_round_trip(vx, vy, vth, x, y, th):
    view = base_pose_to_matrix(vx, vy, vth)
    X, Y, TH = local_pose_to_world(view, x, y, th)
    back = world_pose_to_local(view, X, Y, TH)
    assert back[0] == pytest.approx(x, abs=1e-9) and back[1] == pytest.approx(y, abs=1e-9)
    assert math.isclose(math.cos(back[2] - th), 1.0, abs_tol=1e-9)
    assert base_pose_from_matrix(view)[:2] == pytest.approx((vx, vy))
    assert compose_planar((vx, vy, vth), (x, y, th)) == pytest.approx((X, Y, TH))

"""Intrinsics, pixel <-> camera-frame maps (hypothesis round trips) and robust depth sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from unilm_nav.engine.geometry import (
    CameraIntrinsics,
    DepthUnavailableError,
    InvalidDepthRegionError,
    lift_pixel_to_camera,
    project_point,
    sample_depth,
    unproject_pixel,
)


def test_from_fovy_stretch_head_camera_numbers():
    """Stretch's 480 x 640 portrait head camera with 42 deg horizontal FOV: f ~ 625 px, fovy ~ 54.2 deg."""
    fovy = 2 * math.atan(640 / 480 * math.tan(math.radians(21.0)))
    K = CameraIntrinsics.from_fovy(fovy, 480, 640)
    assert K.fx == pytest.approx(625.2, abs=0.1) and K.fy == K.fx
    assert (K.cx, K.cy) == (240.0, 320.0)
    assert math.degrees(K.fovy) == pytest.approx(54.2, abs=0.05)
    assert math.degrees(K.fovx) == pytest.approx(42.0, abs=1e-9)
    np.testing.assert_allclose(CameraIntrinsics.from_fovx(K.fovx, 480, 640).matrix, K.matrix)


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"fx": 0.0, "fy": 1.0, "cx": 1.0, "cy": 1.0, "width": 2, "height": 2}, "focal"),
        ({"fx": 1.0, "fy": 1.0, "cx": float("nan"), "cy": 1.0, "width": 2, "height": 2}, "cx"),
        ({"fx": 1.0, "fy": 1.0, "cx": 1.0, "cy": 1.0, "width": 2.5, "height": 2}, "width"),
        ({"fx": 1.0, "fy": 1.0, "cx": 1.0, "cy": 1.0, "width": 2, "height": 0}, "height"),
    ],
)
def test_bad_intrinsics_are_rejected(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        CameraIntrinsics(**kwargs)


def test_from_fovy_rejects_degrees():
    with pytest.raises(ValueError, match="degrees"):
        CameraIntrinsics.from_fovy(60.0, 640, 480)


intrinsics_strategy = st.builds(
    lambda f, aspect, w, h, dx, dy: CameraIntrinsics(f, f * aspect, w / 2 + dx, h / 2 + dy, w, h),
    st.floats(50, 2000),
    st.floats(0.8, 1.25),
    st.integers(16, 2000),
    st.integers(16, 2000),
    st.floats(-5, 5),
    st.floats(-5, 5),
)


@settings(max_examples=200)
@given(
    intrinsics_strategy,
    st.floats(0, 1, exclude_max=True),
    st.floats(0, 1, exclude_max=True),
    st.floats(0.05, 50),
)
def test_unproject_then_project_returns_the_pixel(K, fu, fv, z):
    u, v = fu * K.width, fv * K.height
    p = unproject_pixel(u, v, z, K)
    assert p[2] == z
    u2, v2 = project_point(p, K)
    assert u2 == pytest.approx(u, abs=1e-6) and v2 == pytest.approx(v, abs=1e-6)


@settings(max_examples=200)
@given(intrinsics_strategy, st.floats(-20, 20), st.floats(-20, 20), st.floats(0.05, 50))
def test_project_then_unproject_returns_the_point(K, x, y, z):
    p = np.array([x, y, z])
    u, v = project_point(p, K)
    np.testing.assert_allclose(unproject_pixel(u, v, z, K), p, rtol=1e-9, atol=1e-9)


def test_principal_point_and_pixel_centre_convention():
    K = CameraIntrinsics.from_fovy(math.radians(60), 4, 2)
    np.testing.assert_allclose(unproject_pixel(2.0, 1.0, 3.0, K), [0, 0, 3])  # centre of a 4x2 image
    assert project_point([0, 0, 1], K) == (2.0, 1.0)


def test_project_behind_camera_raises():
    K = CameraIntrinsics.from_fovy(1.0, 10, 10)
    with pytest.raises(ValueError, match="behind"):
        project_point([0.0, 0.0, -1.0], K)
    with pytest.raises(ValueError, match="depth"):
        unproject_pixel(1.0, 1.0, 0.0, K)


# --- sample_depth --------------------------------------------------------------------------------


def test_sample_depth_median_ignores_invalid_values():
    depth = np.full((9, 9), 2.0, dtype=np.float32)
    depth[4, 4] = np.nan
    depth[3, 3], depth[5, 5], depth[4, 5] = 0.0, np.inf, 9.0  # holes and one outlier
    assert sample_depth(depth, 4.5, 4.5) == 2.0


def test_sample_depth_widens_the_window_until_something_is_valid():
    depth = np.full((480, 640), 1.25, dtype=np.float32)
    depth[233:248, 313:328] = 0.0  # a 15 x 15 px hole: its centre is 8 px from valid depth
    assert sample_depth(depth, 320.5, 240.5, window=5, max_window=23) == pytest.approx(1.25)
    with pytest.raises(DepthUnavailableError) as info:
        sample_depth(depth, 320.5, 240.5, window=5, max_window=11)
    message = str(info.value)
    assert "u=320.5, v=240.5" in message and "11x11" in message
    assert info.value.window == 11


def test_sample_depth_does_not_widen_off_an_object_without_depth():
    depth = np.zeros((50, 50), dtype=np.float32)
    depth[10, 40] = 1.25  # the only valid pixel, 30 px away: not the asked pixel's surface
    with pytest.raises(InvalidDepthRegionError):
        sample_depth(depth, 10.5, 10.5, window=5, max_window=81)


def test_sample_depth_on_an_edge_returns_a_depth_that_exists():
    depth = np.ones((10, 10), dtype=np.float32)
    depth[:, 5:] = 3.0  # an edge between a 1 m and a 3 m surface, window half on each
    depth[:, :4] = np.nan
    value = sample_depth(depth, 5.0, 5.0, window=3)
    assert value in (1.0, 3.0)  # never 2 m: a point floating between the surfaces


def test_sample_depth_clips_at_the_border_and_checks_the_pixel():
    depth = np.full((6, 8), 0.7, dtype=np.float32)
    assert sample_depth(depth, 0.0, 0.0) == pytest.approx(0.7)
    assert sample_depth(depth, 7.99, 5.99) == pytest.approx(0.7)
    with pytest.raises(ValueError, match="outside"):
        sample_depth(depth, 8.0, 1.0)
    with pytest.raises(ValueError, match="H x W"):
        sample_depth(np.zeros((2, 2, 1)), 0.5, 0.5)


def test_lift_checks_depth_image_matches_intrinsics():
    K = CameraIntrinsics.from_fovy(1.0, 8, 6)
    with pytest.raises(ValueError, match="intrinsics"):
        lift_pixel_to_camera(1.0, 1.0, np.ones((8, 6), dtype=np.float32), K)
    np.testing.assert_allclose(
        lift_pixel_to_camera(4.0, 3.0, np.ones((6, 8), dtype=np.float32), K), [0, 0, 1]
    )

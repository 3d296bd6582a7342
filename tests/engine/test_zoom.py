"""The zoom crop: the window stays inside the view, keeps its aspect, and maps points back exactly."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from unilm_nav.engine.zoom import zoom_window, zoomed_crop


def test_a_centred_point_gets_a_centred_window_of_half_the_size():
    window = zoom_window(320, 240, 160, 120, 2.0)
    assert (window.left, window.top, window.width, window.height) == (80, 60, 160, 120)
    assert (window.enlarged_width, window.enlarged_height) == (320, 240)
    assert window.to_original(0, 0) == (80, 60) and window.to_original(320, 240) == (240, 180)


def test_a_point_in_the_corner_shifts_the_window_inside_the_image():
    window = zoom_window(320, 240, 3, 235, 2.0)
    assert (window.left, window.top) == (0, 120)
    assert window.to_original(6, 230) == pytest.approx((3, 235))


def test_the_enlarged_crop_shows_the_window():
    rgb = np.zeros((240, 320, 3), np.uint8)
    rgb[100:110, 200:210] = 255  # a white 10 px square around (205, 105)
    crop, window = zoomed_crop(rgb, 205, 105, 2.0)
    assert crop.shape == (240, 320, 3)
    rows, cols = np.nonzero(crop[..., 0] > 128)
    u, v = window.to_original(cols.mean() + 0.5, rows.mean() + 0.5)
    assert (u, v) == pytest.approx((205, 105), abs=0.6)
    assert 300 < len(rows) < 500  # the square, twice as large on each side


@pytest.mark.parametrize(
    "bad", [dict(zoom=0.5), dict(zoom=float("nan")), dict(u=float("inf")), dict(width=0)]
)
def test_bad_arguments_are_refused_by_name(bad):
    args = dict(width=320, height=240, u=10.0, v=10.0, zoom=2.0) | bad
    with pytest.raises(ValueError, match="zoom_window"):
        zoom_window(**args)


@settings(max_examples=300, deadline=None)
@given(
    width=st.integers(1, 2000),
    height=st.integers(1, 2000),
    u=st.floats(-50, 2050),
    v=st.floats(-50, 2050),
    zoom=st.floats(1.0, 20.0),
    fu=st.floats(0, 1),
    fv=st.floats(0, 1),
)
def test_windows_stay_inside_and_map_back_monotonically(width, height, u, v, zoom, fu, fv):
    window = zoom_window(width, height, u, v, zoom)
    assert 0 <= window.left and window.left + window.width <= width
    assert 0 <= window.top and window.top + window.height <= height
    assert window.width == max(1, round(width / zoom)) and window.enlarged_width == width
    ou, ov = window.to_original(fu * window.enlarged_width, fv * window.enlarged_height)
    assert window.left <= ou <= window.left + window.width and window.top <= ov <= window.top + window.height
    if 0 <= u <= width and 0 <= v <= height:  # a point in the view is in its window, pushed or not
        assert (
            window.left <= u <= window.left + window.width and window.top <= v <= window.top + window.height
        )

"""The depth snap (``geometry.point_snap``) on its own: a view with no horizontal surface keeps the
point, bad input is refused by name, arbitrary depth never crashes it. On real benchmark views, judged
by the benchmark's checks: tests/eval/test_point_snap_on_benchmark.py.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import settings as hsettings
from hypothesis import strategies as st
from unilm_nav.engine.geometry import CameraIntrinsics
from unilm_nav.engine.geometry.point_snap import SnapConfig, snap_point


def test_a_view_without_a_horizontal_surface_keeps_the_point():
    from unilm_nav.engine.synthetic_episode import make_episode

    obs = make_episode("stretch", "pick").observations[0]  # a wall 2 m in front of the camera
    for kind in ("pick", "place"):
        snap = snap_point(kind, 40.5, 60.5, obs.depth, obs.intrinsics, obs.T_world_cam)
        assert (snap.moved, snap.pixel) == (False, (40.5, 60.5))
        assert "no horizontal support" in snap.reason


def test_bad_input_is_refused_by_name():
    obs_depth = np.ones((4, 6), dtype=np.float32)
    K = CameraIntrinsics(fx=5, fy=5, cx=3, cy=2, width=6, height=4)
    with pytest.raises(ValueError, match="outside the 6x4 view"):
        snap_point("pick", 6.0, 1.0, obs_depth, K, np.eye(4))
    with pytest.raises(ValueError, match="kind must be"):
        snap_point("push", 1.0, 1.0, obs_depth, K, np.eye(4))
    with pytest.raises(ValueError, match="intrinsics describe"):
        snap_point("pick", 1.0, 1.0, np.ones((5, 6)), K, np.eye(4))
    with pytest.raises(ValueError, match="SnapConfig.place_margin_m"):
        SnapConfig(place_margin_m=float("nan"))


_depth_values = st.one_of(st.floats(0.05, 6.0), st.sampled_from([0.0, float("nan"), float("inf")]))


@hsettings(max_examples=60, deadline=None)
@given(
    height=st.integers(3, 24),
    width=st.integers(3, 24),
    data=st.data(),
    kind=st.sampled_from(["pick", "place"]),
    pitch=st.floats(0.0, 1.5),
)
def test_fuzz_any_depth_gives_a_pixel_in_the_view(height, width, data, kind, pitch):
    depth = np.array(
        data.draw(st.lists(_depth_values, min_size=height * width, max_size=height * width)), dtype=np.float32
    ).reshape(height, width)
    u = data.draw(st.floats(0, width, exclude_max=True))
    v = data.draw(st.floats(0, height, exclude_max=True))
    K = CameraIntrinsics(fx=width, fy=width, cx=width / 2, cy=height / 2, width=width, height=height)
    c, s = np.cos(pitch), np.sin(pitch)  # a camera 1 m up looking forward and down by ``pitch``
    T = np.array([[0, -s, c, 0], [-1, 0, 0, 0], [0, -c, -s, 1.0], [0, 0, 0, 1]])
    snap = snap_point(kind, u, v, depth, K, T)
    su, sv = snap.pixel
    assert 0 <= su < width and 0 <= sv < height
    assert snap.moved or snap.pixel == (u, v)
    json.dumps(snap.to_dict())  # the stage record is JSON

"""Depth at a pixel whose own depth is invalid: holes are filled from their surface, objects are not.

Issue 24, item 5: a whole object reading NaN (glass, matte black) used to be lifted onto the table
behind it, silently. The rule (``engine/geometry/depth.py``) fills holes up to ``max_hole`` px
whose ring is one surface and refuses the rest with a typed ``DepthUnavailableError``. Both sides
are tested here on analytic planes (exact truth) and on a MuJoCo render of a cup on a table.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from unilm_nav.engine.geometry import (
    CameraIntrinsics,
    DepthDiscontinuityError,
    DepthUnavailableError,
    InvalidDepthRegionError,
    lift_pixel_to_camera,
    lift_pixel_to_world,
    measure_depth,
    mujoco_camera_pose_from_opencv,
    optical_rotation,
    pose_matrix,
    project_point,
    transform_point,
)
from unilm_nav.engine.geometry.depth import hole_limit_px
from unilm_nav.engine.geometry.frames import invert_pose
from unilm_nav.engine.offscreen import prepare_offscreen_rendering

K = CameraIntrinsics.from_fovy(math.radians(60.0), 640, 480)


def _plane_depth(K: CameraIntrinsics, normal, offset: float) -> np.ndarray:
    """z-depth (m) of the plane ``normal . X = offset`` (camera frame) at every pixel centre."""
    v, u = np.mgrid[0 : K.height, 0 : K.width] + 0.5
    n = np.asarray(normal, dtype=np.float64)
    return (offset / (n[0] * (u - K.cx) / K.fx + n[1] * (v - K.cy) / K.fy + n[2])).astype(np.float32)


def _table() -> np.ndarray:
    """A table seen from 1 m above it, 45 degrees down: depth 0.9 to 3.3 m across the image."""
    tilt = math.radians(45.0)
    return _plane_depth(K, (0.0, math.cos(tilt), math.sin(tilt)), 1.0)


def _true_point(depth: np.ndarray, u: float, v: float) -> np.ndarray:
    return lift_pixel_to_camera(u, v, float(depth[int(v), int(u)]), K)


# --- (a) an object without depth is refused, not lifted onto what is behind it -----------------


@pytest.mark.parametrize("pixel", [(320.5, 240.5), (300.5, 220.5), (339.5, 259.5), (300.5, 240.5)])
def test_a_40px_object_without_depth_is_refused_not_lifted_onto_the_table(pixel):
    """Centre, corners and rim of a 40 x 40 px NaN object: the old widening returned the depth of
    the table around it, as if the object were not there; now the typed failure."""
    depth = _table()
    depth[220:260, 300:340] = np.nan
    with pytest.raises(InvalidDepthRegionError) as info:
        measure_depth(depth, *pixel)
    assert isinstance(info.value, DepthUnavailableError)  # what the pipeline catches
    assert "15x15" in str(info.value) and info.value.to_dict()["reason"] == "invalid_region"


def test_the_hole_limit_scales_with_the_image():
    assert hole_limit_px((480, 640)) == 15 and hole_limit_px((640, 480)) == 15
    assert hole_limit_px((240, 320)) == 8 and hole_limit_px((10, 10)) == 1


def test_an_object_cut_by_the_image_border_is_still_an_object():
    """Outside the image counts as invalid: a NaN object half out of view is not a thin hole."""
    depth = _table()
    depth[0:10, 300:340] = np.nan  # 10 px visible of a larger object
    with pytest.raises(InvalidDepthRegionError):
        measure_depth(depth, 320.5, 4.5)


# --- (b) holes up to 15 x 15 px in one surface keep working ----------------------------------


@pytest.mark.parametrize("size", [1, 3, 7, 11, 15])
def test_holes_up_to_15px_in_a_tilted_plane_lift_within_half_a_centimetre(size):
    truth = _table()
    for top, left in [(240, 320), (100, 500), (400, 60)]:
        depth = truth.copy()
        depth[top : top + size, left : left + size] = 0.0
        for dr, dc in [(0, 0), (size // 2, size // 2), (size - 1, 0), (0, size - 1)]:
            u, v = left + dc + 0.5, top + dr + 0.5
            sample = measure_depth(depth, u, v)
            assert not sample.pixel_valid and sample.valid_px > 0
            error = np.linalg.norm(lift_pixel_to_camera(u, v, depth, K) - _true_point(truth, u, v))
            assert error < 0.005, (size, top, left, dr, dc, error)


def test_a_hole_in_a_noisy_plane_with_a_stray_pixel_is_still_filled():
    """Sensor noise (1 %) and one wild pixel in the ring do not make one surface look like two."""
    rng = np.random.default_rng(0)
    truth = _table()
    depth = (truth * (1 + 0.01 * rng.standard_normal(truth.shape))).astype(np.float32)
    depth[233:248, 313:328] = np.nan
    depth[230, 320] = 9.0  # a flying pixel just outside the hole
    u, v = 320.5, 240.5
    error = np.linalg.norm(lift_pixel_to_camera(u, v, depth, K) - _true_point(truth, u, v))
    assert error < 0.02  # the noise itself is about 1.5 cm at this depth


def test_a_valid_pixel_is_sampled_as_before():
    depth = _table()
    sample = measure_depth(depth, 320.5, 240.5)
    assert sample.pixel_valid and sample.window_px == 5 and sample.valid_px == 25
    assert sample.to_dict()["depth_window_px"] == 5


def test_the_sample_says_how_far_the_window_widened():
    depth = _table()
    depth[233:248, 313:328] = np.nan
    sample = measure_depth(depth, 320.5, 240.5)
    assert sample.window_px == 23 and not sample.pixel_valid
    assert sample.hole_px == 15 * 15 and sample.valid_px == 16 * 4  # the hole's ring
    assert sample.to_dict() == {
        "depth_m": sample.depth_m,
        "depth_window_px": 23,
        "depth_valid_px": 64,
        "pixel_depth_valid": False,
        "depth_hole_px": 225,
    }


# --- (c) a hole straddling a depth edge is refused ------------------------------------------


@pytest.mark.parametrize("pixel", [(320.5, 240.5), (316.5, 240.5), (324.5, 236.5)])
def test_a_hole_on_a_depth_edge_is_refused(pixel):
    depth = np.full((480, 640), 1.5, dtype=np.float32)  # a wall 1.5 m away
    depth[:, :320] = 1.0  # a box face 0.5 m in front of it, edge at u = 320
    depth[235:246, 315:326] = np.nan  # an 11 x 11 px hole on the edge (a stereo shadow)
    with pytest.raises(DepthDiscontinuityError) as info:
        measure_depth(depth, *pixel)
    assert info.value.to_dict()["reason"] == "depth_discontinuity" and info.value.off_surface > 0.1


def test_a_hole_beside_an_edge_but_inside_one_surface_is_filled():
    depth = np.full((480, 640), 1.5, dtype=np.float32)
    depth[:, :300] = 1.0  # the edge 20 px left of the hole: outside the window that fills it
    depth[235:246, 315:326] = np.nan
    assert measure_depth(depth, 320.5, 240.5).depth_m == pytest.approx(1.5)


# --- the same on a MuJoCo render: a cup on a table --------------------------------------------

CUP = {"pos": (0.9, 0.0, 0.80), "radius": 0.05, "half_height": 0.05}
TABLE_TOP = 0.75


def render_cup_on_table() -> dict:
    """Depth and masks of a cup (about 40 px across) on a table, seen from 1 m, 30 degrees down."""
    prepare_offscreen_rendering()  # before mujoco is imported: EGL offscreen, and Triton loaded first
    mujoco = pytest.importorskip("mujoco")
    target = np.array(CUP["pos"])
    eye = np.array([0.0, 0.0, 1.3])
    tilt = -math.atan2(eye[2] - target[2], target[0] - eye[0])
    T_world_cam = pose_matrix(optical_rotation(yaw=0.0, tilt=tilt), eye)
    spec = mujoco.MjSpec()
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 640, 640
    spec.visual.quality.numslices, spec.visual.quality.numstacks = 96, 64
    world = spec.worldbody
    world.add_light(pos=[0, 0, 4], dir=[0, 0, -1])
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[10, 10, 0.1])
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[1.3, 0.0, TABLE_TOP / 2],
        size=[0.8, 0.8, TABLE_TOP / 2],
    )
    world.add_geom(
        name="cup",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        pos=list(CUP["pos"]),
        size=[CUP["radius"], CUP["half_height"], 0],
    )
    pos, quat = mujoco_camera_pose_from_opencv(T_world_cam)
    world.add_camera(name="cam", pos=pos, quat=quat, fovy=60.0)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    try:
        renderer = mujoco.Renderer(model, height=K.height, width=K.width)
    except Exception as exc:  # noqa: BLE001  (no EGL/GL on this machine: any failure means skip)
        pytest.skip(f"MuJoCo offscreen rendering unavailable: {exc}")
    with renderer:
        renderer.update_scene(data, camera="cam")
        renderer.enable_depth_rendering()
        depth = renderer.render().copy()
        renderer.enable_segmentation_rendering()
        seg = renderer.render().copy()[..., 0]
    cup = seg == mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "cup")
    table = seg == mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "table")
    return {"depth": depth, "cup": cup, "table": table, "T_world_cam": T_world_cam}


@pytest.fixture(scope="module")
def cup_on_table():
    return render_cup_on_table()


def test_render_a_glass_cup_that_reads_no_depth_is_refused(cup_on_table):
    """The render's cup is about 40 px across; its pixels read NaN, as a glass one would."""
    depth, cup, T = cup_on_table["depth"], cup_on_table["cup"], cup_on_table["T_world_cam"]
    rows, cols = np.nonzero(cup)
    assert 30 <= cols.max() - cols.min() <= 60 and 30 <= rows.max() - rows.min() <= 60
    u, v = float(np.median(cols)) + 0.5, float(np.median(rows)) + 0.5
    on_cup = lift_pixel_to_world(u, v, depth, K, T)
    assert np.linalg.norm(on_cup[:2] - CUP["pos"][:2]) < CUP["radius"] + 0.005
    glass = depth.copy()
    glass[cup] = np.nan
    with pytest.raises(InvalidDepthRegionError):
        lift_pixel_to_world(u, v, glass, K, T)


def test_render_holes_in_the_table_top_are_filled(cup_on_table):
    depth, table, T = cup_on_table["depth"], cup_on_table["table"], cup_on_table["T_world_cam"]
    # A table-top spot left of the cup, well inside the table's silhouette.
    u, v = project_point(transform_point(invert_pose(T), [0.9, 0.25, TABLE_TOP]), K)
    assert table[int(v) - 10 : int(v) + 11, int(u) - 10 : int(u) + 11].all()
    truth = lift_pixel_to_world(u, v, depth, K, T)
    assert truth[2] == pytest.approx(TABLE_TOP, abs=0.002)
    for size in (5, 10, 15):
        holed = depth.copy()
        top, left = int(v) - size // 2, int(u) - size // 2
        holed[top : top + size, left : left + size] = 0.0
        assert np.linalg.norm(lift_pixel_to_world(u, v, holed, K, T) - truth) < 0.005, size


def test_render_a_hole_on_the_cups_silhouette_is_refused(cup_on_table):
    """A hole half on the cup, half on the table behind it: which surface is unknown."""
    depth, cup, T = cup_on_table["depth"], cup_on_table["cup"], cup_on_table["T_world_cam"]
    rows, cols = np.nonzero(cup)
    row = int(np.median(rows))
    col = int(cols[rows == row].max())  # the cup's right edge on its middle row
    holed = depth.copy()
    holed[row - 5 : row + 6, col - 5 : col + 6] = np.nan
    with pytest.raises(DepthDiscontinuityError):
        lift_pixel_to_world(col + 0.5, row + 0.5, holed, K, T)


# --- fuzz: a finite depth a pixel saw, or the typed error ------------------------------------

_SPECIAL = st.sampled_from([np.nan, 0.0, np.inf, -np.inf, -1.0])


@st.composite
def _depth_images(draw):
    shape = draw(st.tuples(st.integers(1, 40), st.integers(1, 40)))
    dtype = draw(st.sampled_from([np.float32, np.float64]))
    depth = draw(
        hnp.arrays(
            dtype,
            shape,
            elements=st.one_of(st.floats(0.0625, 10.0, width=32), st.floats(width=32), _SPECIAL),
        )
    )
    for _ in range(draw(st.integers(0, 3))):  # invalid rectangles: objects and holes
        r0, c0 = draw(st.integers(0, shape[0] - 1)), draw(st.integers(0, shape[1] - 1))
        r1, c1 = draw(st.integers(r0, shape[0])), draw(st.integers(c0, shape[1]))
        depth[r0:r1, c0:c1] = draw(_SPECIAL)
    return depth


@settings(max_examples=300, deadline=None)
@given(
    depth=_depth_images(),
    fu=st.floats(0.0, 1.0, exclude_max=True),
    fv=st.floats(0.0, 1.0, exclude_max=True),
    window=st.integers(1, 15),
    max_window=st.integers(1, 50),
    max_hole=st.one_of(st.none(), st.integers(0, 20)),
)
def test_fuzz_depth_is_a_seen_depth_or_the_typed_error(depth, fu, fv, window, max_window, max_hole):
    height, width = depth.shape
    u, v = min(fu * width, np.nextafter(width, 0)), min(fv * height, np.nextafter(height, 0))
    with np.errstate(all="raise"):  # no silent overflow or invalid arithmetic either
        try:
            sample = measure_depth(depth, u, v, window, max_window, max_hole)
        except DepthUnavailableError as error:
            assert error.to_dict()["reason"] in ("no_valid_depth", "invalid_region", "depth_discontinuity")
            return
    assert math.isfinite(sample.depth_m) and sample.depth_m > 0
    seen = depth[np.isfinite(depth) & (depth > 0)].astype(np.float64)
    if sample.pixel_valid:  # a depth some pixel saw, never a blend of two
        assert sample.depth_m in seen and 1 <= sample.valid_px <= sample.window_px**2
    else:  # a hole: filled within the range of the depths around it
        assert seen.min() <= sample.depth_m <= seen.max() and sample.valid_px >= 1 and sample.hole_px >= 1

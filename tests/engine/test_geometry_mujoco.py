"""Geometry against MuJoCo ground truth: render a small known scene, lift pixels, recover world points.

The scene is built with ``mujoco.MjSpec``; the camera is placed from an OpenCV ``T_world_cam``
through ``frames.mujoco_camera_pose_from_opencv``. MuJoCo's depth render is z-depth along the
optical axis in metres (``Renderer`` undoes the OpenGL projection), which is our convention, so
lifting with our intrinsics must land on the surfaces MuJoCo ray-casts (``mj_ray``) and on the
analytic surfaces of the primitives. A portrait camera (Stretch's) catches width/height swaps.
"""

from __future__ import annotations

import math

from unilm_nav.engine.offscreen import prepare_offscreen_rendering

prepare_offscreen_rendering()  # before mujoco is imported: EGL offscreen, and Triton loaded first

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from unilm_nav.engine.geometry import (
    CameraIntrinsics,
    base_pose_to_matrix,
    lift_pixel_to_base_frame,
    lift_pixel_to_world,
    mujoco_camera_pose_from_opencv,
    opencv_pose_from_mujoco_camera,
    optical_rotation,
    pose_matrix,
    project_point,
    sample_depth,
    transform_point,
    world_to_base,
)
from unilm_nav.engine.geometry.frames import invert_pose
from unilm_nav.engine.robots import get_robot

BOX = {"name": "box", "pos": (2.0, 0.5, 0.4), "half": (0.3, 0.2, 0.4)}
SPHERE = {"name": "ball", "pos": (2.4, -0.6, 0.3), "radius": 0.3}
FLOATER = {"name": "floater", "pos": (1.6, -0.1, 0.9), "radius": 0.12}

# Stretch standing 0.3 m behind the origin, turned slightly left, looking at the objects.
STRETCH_BASE_POSE = (0.3, 0.0, 0.05)


def _cameras() -> dict[str, tuple[np.ndarray, CameraIntrinsics]]:
    """Two OpenCV cameras: a generic landscape one and Stretch's portrait head camera (half size)."""
    landscape = pose_matrix(optical_rotation(yaw=0.05, tilt=-0.3), (0.2, 0.0, 1.1))
    stretch = get_robot("stretch")
    T_world_stretch_cam = base_pose_to_matrix(*STRETCH_BASE_POSE) @ stretch.T_base_cam()
    half = stretch.intrinsics()
    return {
        "landscape": (landscape, CameraIntrinsics.from_fovy(math.radians(60.0), 320, 240)),
        "stretch": (
            T_world_stretch_cam,
            CameraIntrinsics.from_fovy(half.fovy, half.width // 2, half.height // 2),
        ),
    }


def _build_scene(T_world_cam: np.ndarray, intrinsics: CameraIntrinsics):
    spec = mujoco.MjSpec()
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 640, 640
    # Spheres are drawn as tessellated meshes; finer slices keep the drawn surface within ~2 mm of
    # the analytic one that mj_ray intersects (the default 28 x 16 is off by up to ~8 mm here).
    spec.visual.quality.numslices, spec.visual.quality.numstacks = 96, 64
    world = spec.worldbody
    world.add_light(pos=[0, 0, 4], dir=[0, 0, -1])
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[10, 10, 0.1])
    world.add_geom(name=BOX["name"], type=mujoco.mjtGeom.mjGEOM_BOX, pos=BOX["pos"], size=BOX["half"])
    for ball in (SPHERE, FLOATER):
        world.add_geom(
            name=ball["name"], type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=ball["pos"], size=[ball["radius"], 0, 0]
        )
    pos, quat = mujoco_camera_pose_from_opencv(T_world_cam)
    world.add_camera(name="cam", pos=pos, quat=quat, fovy=math.degrees(intrinsics.fovy))
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


@pytest.fixture(scope="module", params=["landscape", "stretch"])
def rendered(request):
    T_world_cam, intrinsics = _cameras()[request.param]
    model, data = _build_scene(T_world_cam, intrinsics)
    try:
        renderer = mujoco.Renderer(model, height=intrinsics.height, width=intrinsics.width)
    except Exception as exc:  # noqa: BLE001  (no EGL/GL on this machine: any failure means skip)
        pytest.skip(f"MuJoCo offscreen rendering unavailable: {exc}")
    with renderer:
        renderer.update_scene(data, camera="cam")
        rgb = renderer.render().copy()
        renderer.enable_depth_rendering()
        depth = renderer.render().copy()
        renderer.enable_segmentation_rendering()
        seg = renderer.render().copy()
    return {
        "name": request.param,
        "model": model,
        "data": data,
        "T_world_cam": T_world_cam,
        "K": intrinsics,
        "rgb": rgb,
        "depth": depth,
        "seg": seg,
    }


def _geom_id(model, name: str) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)


def _ray_world(T_world_cam: np.ndarray, K: CameraIntrinsics, u: float, v: float) -> np.ndarray:
    d_cam = np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
    d = T_world_cam[:3, :3] @ d_cam
    return d / np.linalg.norm(d)


def test_render_shapes_and_compiled_camera_pose(rendered):
    K = rendered["K"]
    assert rendered["rgb"].shape == (K.height, K.width, 3) and rendered["rgb"].dtype == np.uint8
    assert rendered["depth"].shape == (K.height, K.width)
    model, data = rendered["model"], rendered["data"]
    # The compiled MuJoCo camera, converted back, is the OpenCV pose we asked for.
    T_back = opencv_pose_from_mujoco_camera(data.cam_xpos[0], data.cam_xmat[0])
    np.testing.assert_allclose(T_back, rendered["T_world_cam"], atol=1e-9)
    assert math.isclose(model.cam_fovy[0], math.degrees(K.fovy), rel_tol=1e-9)


def test_lifted_pixels_match_mj_ray_everywhere(rendered):
    model, data, K, T = rendered["model"], rendered["data"], rendered["K"], rendered["T_world_cam"]
    depth, seg = rendered["depth"], rendered["seg"]
    origin = T[:3, 3]
    errors, same_geom, n = [], 0, 0
    geomid = np.zeros(1, dtype=np.int32)
    for row in range(3, K.height, 9):
        for col in range(3, K.width, 9):
            u, v = col + 0.5, row + 0.5  # pixel centre in the engine's convention
            direction = _ray_world(T, K, u, v)
            dist = mujoco.mj_ray(model, data, origin, direction, None, 1, -1, geomid)
            if dist < 0:
                continue
            n += 1
            if seg[row, col, 0] != geomid[0]:
                continue  # a silhouette pixel: the drawn (tessellated) edge and the analytic one differ
            same_geom += 1
            hit = origin + dist * direction
            lifted = lift_pixel_to_world(u, v, float(depth[row, col]), K, T)
            errors.append(np.linalg.norm(lifted - hit))
    errors = np.array(errors)
    assert n > 500
    assert errors.max() < 0.01, f"max lift error {errors.max():.4f} m"
    assert np.median(errors) < 0.001, (
        f"median lift error {np.median(errors):.4f} m (pixel-centre convention?)"
    )
    assert same_geom / n > 0.97


def test_sphere_front_surface_recovered(rendered):
    model, K, T = rendered["model"], rendered["K"], rendered["T_world_cam"]
    for ball in (SPHERE, FLOATER):
        centre = np.array(ball["pos"])
        u, v = project_point(transform_point(invert_pose(T), centre), K)
        assert K.contains(u, v)
        assert rendered["seg"][int(v), int(u), 0] == _geom_id(model, ball["name"])
        # Analytic front hit of the ray through (u, v) on the sphere.
        o, d = T[:3, 3], _ray_world(T, K, u, v)
        b = d @ (centre - o)
        t = b - math.sqrt(b * b - (np.sum((centre - o) ** 2) - ball["radius"] ** 2))
        lifted = lift_pixel_to_world(u, v, rendered["depth"], K, T)  # robust window sampling
        assert np.linalg.norm(lifted - (o + t * d)) < 0.01
        assert abs(np.linalg.norm(lifted - centre) - ball["radius"]) < 0.01


def test_box_top_and_floor_points_recovered(rendered):
    model, K, T = rendered["model"], rendered["K"], rendered["T_world_cam"]
    top = BOX["pos"][2] + BOX["half"][2]
    targets = {"box": np.array([BOX["pos"][0], BOX["pos"][1], top]), "floor": np.array([1.5, 0.6, 0.0])}
    for name, point in targets.items():
        u, v = project_point(transform_point(invert_pose(T), point), K)
        assert rendered["seg"][int(v), int(u), 0] == _geom_id(model, name), name
        lifted = lift_pixel_to_world(u, v, rendered["depth"], K, T)
        assert np.linalg.norm(lifted - point) < 0.01, (name, lifted, point)


def test_base_frame_lift_agrees_with_world_lift(rendered):
    K, T_world_cam = rendered["K"], rendered["T_world_cam"]
    T_world_base = base_pose_to_matrix(*STRETCH_BASE_POSE)
    T_base_cam = invert_pose(T_world_base) @ T_world_cam
    u, v = K.width * 0.5, K.height * 0.7
    p_base = lift_pixel_to_base_frame(u, v, rendered["depth"], K, T_base_cam)
    p_world = lift_pixel_to_world(u, v, rendered["depth"], K, T_world_cam)
    np.testing.assert_allclose(p_base, world_to_base(T_world_base, p_world), atol=1e-9)


def test_background_depth_is_the_far_plane_not_invalid(rendered):
    """MuJoCo writes the far clip distance where nothing is hit; episode writers must mark it invalid."""
    model, depth = rendered["model"], rendered["depth"]
    far = model.vis.map.zfar * model.stat.extent
    if rendered["name"] == "landscape":  # this camera sees sky above the horizon
        assert np.isclose(depth[0].max(), far, rtol=1e-3)
    assert np.all(np.isfinite(depth)) and depth.min() > 0
    assert 0 < sample_depth(depth, rendered["K"].width / 2, rendered["K"].height - 1) < far

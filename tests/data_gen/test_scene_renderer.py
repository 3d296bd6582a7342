"""The renderer's camera model: pixels and depth must match the OpenCV pinhole exactly, for portrait,
landscape, non-square pixels and off-centre principal points."""

from __future__ import annotations

import numpy as np
import pytest
from unilm_nav.data_gen.scenes import build_scene

pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def scene_and_render():
    from unilm_nav.data_gen import render

    scene = build_scene("room", 3, 0)
    try:
        render.SceneRenderer(scene.model, 16, 16).close()
    except Exception as error:  # noqa: BLE001 - any GL failure means: skip, not fail
        pytest.skip(f"no offscreen OpenGL (MUJOCO_GL=egl): {error}")
    return scene, render


INTRINSICS = [
    ("landscape", lambda r: r.CameraIntrinsics.from_fovy(np.radians(60.0), 160, 120)),
    ("portrait", lambda r: r.CameraIntrinsics.from_fovy(np.radians(60.0), 120, 160)),
    ("off_centre", lambda r: r.CameraIntrinsics(150.0, 130.0, 60.0, 70.0, 160, 120)),
]


@pytest.mark.parametrize("name,make", INTRINSICS, ids=[n for n, _ in INTRINSICS])
def test_unprojected_depth_lands_on_floor_and_walls(name, make, scene_and_render):
    scene, render = scene_and_render
    info, K = scene.info, make(render)
    T = render.look_at((0.3, -0.2, 1.6), (1.5, 0.8, 0.0))
    with render.SceneRenderer(scene.model, K.width, K.height) as renderer:
        view = renderer.render(scene.data, T, K)
    us, vs = np.meshgrid(np.arange(K.width) + 0.5, np.arange(K.height) + 0.5)
    z = view.depth
    cam = np.stack([(us - K.cx) / K.fx * z, (vs - K.cy) / K.fy * z, z, np.ones_like(z)], axis=-1)
    world = cam @ T.T
    checks = [("floor", 2, 0.0), ("wall_east", 0, info.room.x_max), ("wall_north", 1, info.room.y_max)]
    seen = 0
    for entity_name, axis, value in checks:
        panel = info.entity(entity_name).geom_ids[0]
        mask = view.segmentation == panel
        if mask.sum() < 20:
            continue
        seen += 1
        error = np.abs(world[..., axis][mask] - value)
        assert np.percentile(error, 99) < 0.005, f"{name}: {entity_name} off by {error.max():.4f} m"
    assert seen >= 2


def test_point_projects_to_rendered_pixel_and_depth(scene_and_render):
    scene, render = scene_and_render
    K = render.CameraIntrinsics.from_fovy(np.radians(55.0), 120, 160)  # portrait, 480x640-like aspect
    T = render.look_at((0.0, 0.0, 1.2), (2.0, 0.5, 0.6))
    with render.SceneRenderer(scene.model, K.width, K.height) as renderer:
        view = renderer.render(scene.data, T, K, rgb=False, segmentation=False)
    x_wall = scene.info.room.x_max
    point = np.array([x_wall, 0.5, 0.9])  # on the east wall
    u, v, z = render.project_points(point[None], T, K)[0]
    assert 0 <= u < K.width and 0 <= v < K.height
    assert view.depth[int(v), int(u)] == pytest.approx(z, abs=0.03)


def test_intrinsics_and_errors(scene_and_render):
    scene, render = scene_and_render
    K = render.CameraIntrinsics.from_fovy(np.radians(60.0), 480, 640)
    assert K.cx == 240 and K.cy == 320 and K.fx == K.fy and np.degrees(K.fovy) == pytest.approx(60.0)
    with render.SceneRenderer(scene.model, 32, 24) as renderer, pytest.raises(ValueError, match="32 x 24"):
        renderer.render(scene.data, np.eye(4), K)
    renderer.close()  # idempotent
    with pytest.raises(RuntimeError, match="after close"):
        renderer.render(scene.data, np.eye(4), render.CameraIntrinsics.from_fovy(np.radians(60.0), 32, 24))


def test_one_intrinsics_type_and_one_pixel_convention(scene_and_render):
    from unilm_nav.engine.geometry import CameraIntrinsics, project_point

    _, render = scene_and_render
    assert render.CameraIntrinsics is CameraIntrinsics
    K = CameraIntrinsics(150.0, 130.0, 60.0, 70.0, 160, 120)
    T = render.look_at((0.3, -0.2, 1.6), (1.5, 0.8, 0.0))
    points = np.array([[1.5, 0.8, 0.0], [2.0, 0.1, 0.5], [1.0, 1.0, 1.0]])
    T_cam_world = np.linalg.inv(T)
    for point, (u, v, z) in zip(points, render.project_points(points, T, K)):
        p_cam = T_cam_world[:3, :3] @ point + T_cam_world[:3, 3]
        assert (u, v) == pytest.approx(project_point(p_cam, K)) and z == pytest.approx(p_cam[2])

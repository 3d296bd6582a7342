"""Contract tests for every registered scene family (build, step, render, determinism, placement,
occupancy, segmentation), on small images so the file runs in well under a minute on two cores."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from unilm_nav.data_gen.scenes import (
    FLOOR,
    GENERATOR_VERSION,
    Rect2D,
    build_scene,
    get_family,
    list_families,
    occupancy_grid,
)

mujoco = pytest.importorskip("mujoco")

FAMILIES = list_families()
SEEDS = (0, 1, 2)
W, H = 160, 120


@pytest.fixture(scope="session")
def scenes():
    """One scene per (family, seed), built once; tests that step physics work on copies of the data."""
    return {(family, seed): build_scene(family, seed, 0) for family in FAMILIES for seed in SEEDS}


@pytest.fixture(scope="session")
def render_module():
    """The renderer module, or a clean skip where no offscreen GL context can be made."""
    from unilm_nav.data_gen import render

    scene = build_scene("room", 0, 0)
    try:
        render.SceneRenderer(scene.model, 16, 16).close()
    except Exception as error:  # noqa: BLE001 - any GL failure means: skip, not fail
        pytest.skip(f"no offscreen OpenGL (MUJOCO_GL=egl): {error}")
    return render


def _fresh_data(scene):
    data = mujoco.MjData(scene.model)
    data.qpos[:], data.qvel[:] = scene.data.qpos, scene.data.qvel
    mujoco.mj_forward(scene.model, data)
    return data


def _overview(info, render):
    room = info.room
    eye = (room.x_min + 0.3, room.y_min + 0.3, room.wall_height - 0.3)
    return render.look_at(eye, (0.0, 0.0, 0.5)), render.CameraIntrinsics.from_fovy(np.radians(70.0), W, H)


def test_registry_lists_families_and_suggests_on_typo():
    assert {"room", "kitchen", "living_room", "bedroom"} <= set(FAMILIES)
    with pytest.raises(KeyError, match="Did you mean .kitchen."):
        get_family("kitchn")
    with pytest.raises(ValueError, match="generator_version"):
        build_scene("room", 0, 0, generator_version=GENERATOR_VERSION + 1)


def test_import_does_not_load_mujoco():
    code = "import sys, unilm_nav.data_gen.scenes; assert 'mujoco' not in sys.modules, 'mujoco imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("family", FAMILIES)
def test_family_contract(family, scenes, render_module):
    for seed in SEEDS:
        scene = scenes[(family, seed)]
        info, model = scene.info, scene.model
        assert (
            info.family == family and info.base_seed == seed and info.generator_version == GENERATOR_VERSION
        )
        assert 1 <= len(info.receptacles) <= 3
        assert len(info.objects) >= 1
        assert len(info.geom_entity) == model.ngeom
        for entity in info.entities:
            assert all(info.geom_entity[g] == info.entities.index(entity) for g in entity.geom_ids)
            if entity.movable:
                assert model.body_jntnum[entity.body_id] == 1 and entity.mass > 0.005, entity.name
        data = _fresh_data(scene)
        for _ in range(100):
            mujoco.mj_step(model, data)
        assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()

        T, K = _overview(info, render_module)
        with render_module.SceneRenderer(model, W, H) as renderer:
            view = renderer.render(data, T, K)
        assert view.rgb.shape == (H, W, 3) and view.rgb.dtype == np.uint8
        assert view.depth.shape == (H, W) and view.depth.dtype == np.float32
        assert view.segmentation.shape == (H, W) and view.segmentation.dtype == np.int32
        assert view.rgb.mean() > 40, "image too dark"
        valid = view.depth > 0
        assert valid.mean() > 0.99, "an inside view of a closed room should hit something everywhere"
        assert np.isfinite(view.depth).all() and view.depth[valid].max() < 15.0
        assert view.segmentation.min() >= -1 and view.segmentation.max() < model.ngeom


def test_same_seed_same_scene_and_pixels_other_seed_differs(render_module):
    a, b = build_scene("room", 7, 3), build_scene("room", 7, 3)
    assert a.spec.to_xml() == b.spec.to_xml()
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    assert a.info == b.info
    T, K = _overview(a.info, render_module)
    views = []
    for scene in (a, b):
        with render_module.SceneRenderer(scene.model, W, H) as renderer:
            views.append(renderer.render(scene.data, T, K))
    np.testing.assert_array_equal(views[0].rgb, views[1].rgb)
    np.testing.assert_array_equal(views[0].depth, views[1].depth)
    np.testing.assert_array_equal(views[0].segmentation, views[1].segmentation)
    assert build_scene("room", 7, 4).spec.to_xml() != a.spec.to_xml()
    assert build_scene("room", 8, 3).spec.to_xml() != a.spec.to_xml()


def test_same_seed_same_spec_in_another_process():
    """Regeneration from a seed must not depend on the process (hash seeds, import order)."""
    import hashlib
    import os

    code = (
        "import hashlib; from unilm_nav.data_gen.scenes import build_scene; "
        "print(hashlib.sha256(build_scene('kitchen', 11, 2).spec.to_xml().encode()).hexdigest())"
    )
    env = dict(os.environ, PYTHONHASHSEED="12345")
    other = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True)
    here = hashlib.sha256(build_scene("kitchen", 11, 2).spec.to_xml().encode()).hexdigest()
    assert other.stdout.strip() == here


def test_objects_rest_on_their_support(scenes):
    for scene in scenes.values():
        info, data = scene.info, _fresh_data(scene)
        for _ in range(200):
            mujoco.mj_step(scene.model, data)
        for entity in info.objects + info.anchors:
            support = 0.0 if entity.support == FLOOR else info.entity(entity.support).surface.height
            z = data.xpos[entity.body_id][2] - entity.half_extents[2]
            assert abs(z - support) < 0.01, (
                f"{info.family}/{info.base_seed}: {entity.name} bottom at {z:.3f} m"
            )
            if entity.support != FLOOR:
                surface = info.entity(entity.support).surface
                assert surface.rect.contains(data.xpos[entity.body_id][None, :2])[0], entity.name


def test_surface_items_do_not_overlap(scenes):
    for scene in scenes.values():
        info = scene.info
        for receptacle in info.receptacles:
            items = info.on(receptacle.name)
            for i, a in enumerate(items):
                for b in items[i + 1 :]:
                    gap = np.hypot(*(np.subtract(a.position[:2], b.position[:2])))
                    assert gap >= np.hypot(*a.half_extents[:2]) + np.hypot(*b.half_extents[:2]) - 0.006


def test_occupancy_grid_marks_furniture_and_walls_and_keeps_centre_free(scenes):
    for scene in scenes.values():
        info = scene.info
        grid = occupancy_grid(info, resolution=0.05)
        assert grid.occupied.dtype == bool and grid.resolution == 0.05
        for entity in info.receptacles + info.obstacles:
            assert not grid.is_free(*entity.footprint.centre), entity.name
            for corner in entity.footprint.corners():
                assert not grid.is_free(*corner), f"{entity.name} corner"
        for entity in info.objects:
            if entity.support == FLOOR:
                assert not grid.is_free(*entity.footprint.centre), entity.name
        room = info.room
        assert not grid.is_free(room.x_min - 0.05, 0.0) and not grid.is_free(0.0, room.y_max + 0.05)
        clear = get_family(info.family).spawn_clearance - 0.1
        for x, y in [(0, 0), (clear, 0), (0, -clear), (-clear, clear)]:
            assert grid.is_free(x, y), f"{info.family}/{info.base_seed}: ({x}, {y}) should be free"
        free_fraction = 1 - grid.occupied.mean()
        assert 0.3 < free_fraction < 0.97


def test_segmentation_at_projected_object_centre_names_that_object(scenes, render_module):
    render = render_module
    K = render.CameraIntrinsics(90.0, 90.0, 40.0, 30.0, 80, 60)  # off-centre principal point on purpose
    for family in FAMILIES:
        scene = scenes[(family, 0)]
        info = scene.info
        with render.SceneRenderer(scene.model, 80, 60, geom_groups=(0, 1, 2)) as renderer:
            for entity in info.objects + info.anchors:
                centre = np.asarray(entity.position)
                top = centre + [0.0, 0.0, entity.half_extents[2]]
                T = render.look_at(top + [0.02, -0.03, 0.5], top)  # nearly straight down: nothing occludes it
                view = renderer.render(scene.data, T, K, rgb=False, depth=False)
                u, v, _ = render.project_points(centre[None], T, K)[0]
                index = info.entity_index_image(view.segmentation)[int(v), int(u)]
                assert index >= 0 and info.entities[index].name == entity.name, (
                    f"{family}: pixel ({u:.1f}, {v:.1f}) shows {info.entities[index].name if index >= 0 else None}"
                    f", expected {entity.name}"
                )


def test_rect_overlap_and_contains():
    a = Rect2D((0.0, 0.0), (1.0, 0.5), 0.0)
    assert a.overlaps(Rect2D((1.9, 0.0), (1.0, 0.5), 0.0))
    assert not a.overlaps(Rect2D((2.1, 0.0), (1.0, 0.5), 0.0))
    assert a.overlaps(Rect2D((2.1, 0.0), (1.0, 0.5), 0.0), clearance=0.2)
    assert a.overlaps(Rect2D((0.0, 1.2), (0.5, 0.5), np.pi / 4))  # its corner dips to y = 0.49
    assert not a.overlaps(Rect2D((0.0, 1.25), (0.5, 0.5), np.pi / 4))
    inside = a.contains(np.array([[0.9, 0.4], [1.1, 0.0], [0.0, -0.6]]))
    assert inside.tolist() == [True, False, False]

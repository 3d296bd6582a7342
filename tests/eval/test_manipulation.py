"""Manipulation execution on real generated MuJoCo scenes: snap-grasp reach checks and place physics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scene_helpers import object_on_receptacle, stretch_pose_facing
from unilm_nav.data_gen.scenes import build_scene
from unilm_nav.engine.robots import get_robot
from unilm_nav.eval.manipulation import check_pick, simulate_place


@pytest.fixture(scope="module")
def scene():
    return build_scene("room", base_seed=3, index=0)


def _free_surface_point(scene, receptacle, clearance=0.12):
    surface = receptacle.surface
    (cx, cy), (hx, hy), yaw = surface.rect.centre, surface.rect.half_size, surface.rect.yaw
    others = [
        np.array(o.position[:2])
        for o in scene.info.objects + scene.info.anchors
        if o.support == receptacle.name
    ]
    for fx in np.linspace(-0.5, 0.5, 5):
        for fy in np.linspace(-0.5, 0.5, 5):
            local = np.array([fx * hx, fy * hy])
            point = (
                np.array([cx, cy])
                + np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]) @ local
            )
            if all(np.linalg.norm(point - o) > clearance for o in others):
                return np.array([point[0], point[1], surface.height]), (hx, hy, yaw)
    pytest.skip("no free spot on the receptacle")


def test_place_on_free_surface_succeeds_and_off_the_edge_fails(scene):
    obj, receptacle = object_on_receptacle(scene)
    point, (hx, _, yaw) = _free_surface_point(scene, receptacle)
    ok = simulate_place(scene, obj.name, point, receptacle.name)
    assert ok.success, ok.reason
    outward = np.array([math.cos(yaw), math.sin(yaw), 0.0]) * (hx + 0.15)
    centre = np.array([*receptacle.surface.rect.centre, receptacle.surface.height])
    fell = simulate_place(scene, obj.name, centre + outward, receptacle.name)
    assert not fell.success and "fell" in fell.reason


def test_pick_reachable_and_bad_poses_fail_with_reasons(scene):
    robot = get_robot("stretch")
    obj, receptacle = object_on_receptacle(scene)
    target = np.array(obj.position)
    good = stretch_pose_facing(target, receptacle.position[:2], 0.75 * robot.arm.max_reach - 0.15)
    result = check_pick(scene, robot, good, target, obj.name)
    assert result.success, result.reason
    far = stretch_pose_facing(target, receptacle.position[:2], robot.arm.max_reach + 0.5)
    assert "IK cannot reach" in check_pick(scene, robot, far, target, obj.name).reason
    facing_away = (good[0], good[1], good[2] + math.pi)
    assert not check_pick(scene, robot, facing_away, target, obj.name).success
    air = target + np.array([0.0, 0.0, 0.25])
    assert "not on the target" in check_pick(scene, robot, good, air, obj.name).reason

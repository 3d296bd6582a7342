"""Registry-wide: every scene family yields rendered, labelled episodes, and every label is right by
construction (checked against the simulator's geometry, independently of how it was chosen)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from unilm_nav.data_gen import navigation
from unilm_nav.data_gen.config import DatasetConfig
from unilm_nav.data_gen.episodes import RenderConfig, camera_intrinsics
from unilm_nav.data_gen.labels import LabelError
from unilm_nav.data_gen.scene_job import labelled_episodes
from unilm_nav.data_gen.scenes import list_families
from unilm_nav.engine.geometry import (
    base_pose_to_matrix,
    heading_to_face,
    lift_pixel_to_world,
    world_pose_to_local,
    world_to_base,
)
from unilm_nav.engine.geometry.ik import solve_position_ik
from unilm_nav.engine.geometry.occupancy import footprints_collide
from unilm_nav.engine.robots import get_robot

pytest.importorskip("mujoco")
SCALE = 0.25
MAX_INDICES = 6


def _collect(robot: str, family: str | None, want: set[str]) -> list:
    """Labelled episodes of ``robot`` in ``family`` from scene indices 0.. until every task in ``want``
    has one (or ``MAX_INDICES`` scenes were tried)."""
    found, outcomes = set(), []
    for index in range(MAX_INDICES):
        cfg = DatasetConfig(
            scenes=index + 1,
            robot=robot,
            families=(family,) if family else (),
            render=RenderConfig(image_scale=SCALE),
        )
        for task, outcome in labelled_episodes(cfg, index):
            outcomes.append((task, outcome))
            if not isinstance(outcome, LabelError):
                found.add(task)
        if want <= found:
            break
    return outcomes


@pytest.fixture(scope="session")
def family_episodes(render_check):
    return {family: _collect("stretch", family, {"pick", "place"}) for family in list_families()}


@pytest.fixture(scope="session")
def b2z1_episodes(render_check):
    return _collect("b2z1", None, {"pick"})


@pytest.fixture(scope="session")
def render_check():
    from unilm_nav.data_gen import render
    from unilm_nav.data_gen.scenes import build_scene

    try:
        render.SceneRenderer(build_scene("room", 0, 0).model, 16, 16).close()
    except Exception as error:  # noqa: BLE001 - any GL failure means: skip, not fail
        pytest.skip(f"no offscreen OpenGL (MUJOCO_GL=egl): {error}")


def _labelled(outcomes):
    return [o for _, o in outcomes if not isinstance(o, LabelError)]


def _finite(value) -> bool:
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return all(_finite(v) for v in value)
    return not isinstance(value, float) or math.isfinite(value)


@pytest.mark.parametrize("family", list_families())
def test_every_family_renders_and_labels(family, family_episodes):
    outcomes = family_episodes[family]
    labelled = _labelled(outcomes)
    assert labelled, f"{family}: no episode labelled; rejections {[o.reason for _, o in outcomes]}"
    assert {e.episode.task.kind for e in labelled} == {"pick", "place"}, family
    K = camera_intrinsics(get_robot("stretch"), SCALE)
    for item in labelled:
        assert item.episode.num_views == 5
        for obs, view in zip(item.episode.observations, item.rendered.views):
            assert obs.rgb.shape == (K.height, K.width, 3) and obs.intrinsics == K
            assert np.isfinite(obs.depth).all() and (obs.depth >= 0).all() and (obs.depth > 0).mean() > 0.9
            assert view.entity_image.shape == obs.depth.shape and view.entity_image.max() < len(
                item.rendered.info.entities
            )
            robot = get_robot("stretch")
            np.testing.assert_allclose(
                obs.T_world_cam, base_pose_to_matrix(*obs.base_pose) @ robot.T_base_cam()
            )
        assert _finite(item.labels.to_dict()), item.episode.episode_id


def _all(family_episodes, b2z1_episodes):
    items = [e for outcomes in family_episodes.values() for e in _labelled(outcomes)]
    return items + _labelled(b2z1_episodes)


def test_best_view_has_the_highest_score(family_episodes, b2z1_episodes):
    for item in _all(family_episodes, b2z1_episodes):
        view = item.labels.view
        assert view.scores[view.best_view] == max(view.scores)
        assert all(0.0 <= s <= 1.0 for s in view.scores)


def test_pick_pixel_shows_the_target(family_episodes, b2z1_episodes):
    picks = [e for e in _all(family_episodes, b2z1_episodes) if e.episode.task.kind == "pick"]
    assert picks
    for item in picks:
        info, labels = item.rendered.info, item.labels
        image = item.rendered.views[labels.view.best_view].entity_image
        u, v = labels.pixel
        assert image[int(v), int(u)] == info.entity_index(item.rendered.approach.target.entity)


def test_place_pixel_lifts_onto_the_surface_inside_the_margin_and_the_relation(family_episodes):
    places = [
        e
        for outcomes in family_episodes.values()
        for e in _labelled(outcomes)
        if e.episode.task.kind == "place"
    ]
    assert places
    kinds = set()
    for item in places:
        info, labels = item.rendered.info, item.labels
        target = item.rendered.approach.target
        receptacle = info.entity(target.receptacle)
        obs = item.episode.observations[labels.view.best_view]
        point = lift_pixel_to_world(*labels.pixel, obs.depth, obs.intrinsics, obs.T_world_cam)
        surface, margin = receptacle.surface, labels.affordance.margin
        assert abs(point[2] - surface.height) <= 0.015, item.episode.episode_id
        assert surface.rect.contains(point[None, :2], margin=margin - 1e-6)[0], item.episode.episode_id
        assert labels.relation.holds(point[None, :2])[0], (item.episode.episode_id, labels.relation.kind)
        for other in info.on(receptacle.name):
            gap = math.dist(point[:2], other.position[:2]) - math.hypot(*other.half_extents[:2])
            assert gap >= target.held_radius + 0.02 - 0.01, (item.episode.episode_id, other.name)
        assert item.episode.task.instruction == labels.relation.instruction(
            target.object_words, target.receptacle_words
        )
        kinds.add(labels.relation.kind)
    assert len(kinds) >= 2, f"only relations {kinds} among {len(places)} place episodes"


def test_base_pose_is_collision_free_reachable_and_ik_feasible(family_episodes, b2z1_episodes):
    for item in _all(family_episodes, b2z1_episodes):
        robot = get_robot(item.episode.robot)
        labels, grid = item.labels, item.rendered.grid
        pose = labels.base_pose
        assert not footprints_collide(
            grid,
            np.array([pose.pose_world]),
            robot.footprint_length,
            robot.footprint_width,
            0.03,
            outside_occupied=True,
        )[0]
        target_in_goal = world_to_base(base_pose_to_matrix(*pose.pose_world), np.array(labels.target_world))
        assert solve_position_ik(robot, target_in_goal, tolerance_m=0.01).success
        assert 0.7 - 1e-9 <= robot.reach_of(target_in_goal) / robot.arm.max_reach <= 0.8 + 1e-9
        assert pose.pose_world[2] == pytest.approx(
            heading_to_face(pose.pose_world[:2], labels.target_world[:2], robot.arm.mount_angle), abs=1e-9
        )
        best = item.episode.observations[labels.view.best_view]
        assert navigation.reachable(grid, best.base_pose[:2], pose.pose_world[:2], robot.agent_radius)
        assert pose.pose_local == pytest.approx(
            world_pose_to_local(best.T_world_base, *pose.pose_world), abs=1e-9
        )


def test_b2z1_episodes_exist(b2z1_episodes):
    assert _labelled(b2z1_episodes), [o.reason for _, o in b2z1_episodes]


def test_labelled_arm_is_clear_of_the_scene(family_episodes, b2z1_episodes):
    """Checked on a scene rebuilt from the record's seed, independently of the labeller's checker:
    the arm, posed by IK at the labelled base pose, touches only the pick target (place: nothing, at
    the release point); and the feasible set's counts show the check ran."""
    from unilm_nav.data_gen.arm_clearance import RobotSceneChecker, place_carry_point
    from unilm_nav.data_gen.scenes import build_scene

    checked = 0
    for item in _all(family_episodes, b2z1_episodes):
        robot, info = get_robot(item.episode.robot), item.rendered.info
        target, labels = item.rendered.approach.target, item.labels
        checker = RobotSceneChecker(build_scene(info.family, info.base_seed, info.index), robot)
        pose = labels.base_pose.pose_world
        hand = np.array(labels.target_world)
        if target.kind == "place":
            hand = place_carry_point(hand, target.object_half_height)
        ik = solve_position_ik(robot, world_to_base(base_pose_to_matrix(*pose), hand), tolerance_m=0.01)
        assert ik.success, item.episode.episode_id
        allowed = (target.entity,) if target.kind == "pick" else ()
        assert checker.colliding([pose], ik.joint_names, ik.q, allowed) == [None], item.episode.episode_id
        counts = labels.base_pose.feasible["counts"]
        assert counts["arm_clear"] <= counts["ik_feasible"] <= counts["collision_free"] <= counts["sampled"]
        checked += 1
    assert checked >= 5

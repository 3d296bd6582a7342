"""Issue 24, items 1 and 4 on real MuJoCo scenes: a grasp point must be on the object (not 2.9 cm above
it), and a relational place succeeds only where the relation holds at the object's resting place."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scene_helpers import object_on_receptacle, stretch_pose_facing
from unilm_nav.data_gen.grasp_surface import GRASP_SURFACE_TOLERANCE, grasp_on_object
from unilm_nav.data_gen.scenes import build_scene
from unilm_nav.engine.robots import get_robot
from unilm_nav.eval.baselines import get_baseline
from unilm_nav.eval.execute import execute_leg, relation_at_rest
from unilm_nav.eval.manipulation import check_pick, simulate_place


@pytest.fixture(scope="module")
def scene():
    return build_scene("room", base_seed=3, index=0)


def test_a_grasp_point_above_the_object_fails_and_one_on_its_top_succeeds(scene):
    """The issue's case: 2.9 cm above the object passed the old 3 cm rule; a snap grasp there closes on air."""
    robot = get_robot("stretch")
    obj, receptacle = object_on_receptacle(scene)
    top = np.array([obj.position[0], obj.position[1], obj.position[2] + obj.half_extents[2]])
    pose = stretch_pose_facing(top, receptacle.position[:2], 0.75 * robot.arm.max_reach - 0.15)

    air = top + np.array([0.0, 0.0, 0.029])
    on, off = grasp_on_object(scene, obj.name, air)
    assert not on and off == pytest.approx(0.029, abs=0.002)
    result = check_pick(scene, robot, pose, air, obj.name)
    assert not result.success and result.details["stage"] == "affordance"
    assert "not on the target" in result.reason and "2.9 cm outside" in result.reason

    for lift in (0.0, -0.01, 0.8 * GRASP_SURFACE_TOLERANCE):  # on the top, inside, just above
        point = top + np.array([0.0, 0.0, lift])
        assert grasp_on_object(scene, obj.name, point)[0], lift
        assert check_pick(scene, robot, pose, point, obj.name).success, lift


def _place_rel_leg(smoke_episodes):
    (leg,) = smoke_episodes["place-rel"].legs
    assert leg.labels.relation is not None and leg.labels.relation.kind != "on"
    return leg


def _surface_points(relation, margin: float = 0.06, steps: int = 9):
    """World points (x, y) spread over the relation's surface, inside ``margin`` of its edges."""
    (cx, cy), (hx, hy), yaw = relation.surface_centre, relation.surface_half, relation.surface_yaw
    c, s = math.cos(yaw), math.sin(yaw)
    for fx in np.linspace(-1.0, 1.0, steps):
        for fy in np.linspace(-1.0, 1.0, steps):
            lx, ly = fx * (hx - margin), fy * (hy - margin)
            yield np.array([cx + c * lx - s * ly, cy + s * lx + c * ly])


def _clear_of_things(leg, xy, clearance: float = 0.12) -> bool:
    info = leg.scene.info
    others = [e for e in info.objects + info.anchors if e.support == leg.receptacle_name]
    return all(np.linalg.norm(xy - np.asarray(e.position[:2])) > clearance for e in others)


def test_a_place_that_rests_outside_the_relation_fails_and_the_label_succeeds(smoke_episodes):
    """Before: any rest on the receptacle was a success, whatever the instruction's relation said."""
    leg = _place_rel_leg(smoke_episodes)
    relation = leg.labels.relation
    height = leg.scene.info.entity(leg.receptacle_name).surface.height
    outside = [
        xy for xy in _surface_points(relation) if not relation.holds([xy])[0] and _clear_of_things(leg, xy)
    ]
    assert outside, "the relation covers the whole surface"
    tried = 0
    for xy in outside:
        placed = simulate_place(leg.scene, leg.object_name, (*xy, height), leg.receptacle_name)
        if not placed.success:
            continue  # toppled or rolled: not the case this test is about
        tried += 1
        judged = relation_at_rest(relation, placed)  # the old scorer stopped at ``placed``
        assert not judged.success and judged.details["stage"] == "affordance"
        assert "came to rest on the receptacle but not" in judged.reason
        assert judged.details["rest_position"] == placed.details["rest_position"]
        break
    assert tried, "no place outside the relation came to rest on the receptacle"

    oracle = get_baseline("oracle").goals([leg])[0]
    executed = execute_leg(leg, oracle)
    assert executed.success, executed.reason
    assert relation.holds([executed.details["rest_position"][:2]])[0]


def test_the_plain_instruction_holds_anywhere_it_rests(smoke_episodes):
    (leg,) = smoke_episodes["place"].legs
    relation = leg.labels.relation
    assert relation is None or relation.kind == "on"
    placed = simulate_place(leg.scene, leg.object_name, leg.labels.target_world, leg.receptacle_name)
    assert placed.success, placed.reason
    assert relation_at_rest(relation, placed) is placed


def test_every_labelled_pick_point_is_on_its_object(smoke_episodes):
    """The labeller keeps the scorer's rule, so the oracle's grasp is on the object by construction."""
    picks = [leg for episode in smoke_episodes.values() for leg in episode.legs if leg.kind == "pick"]
    assert len(picks) >= 2  # the pick cell and the pick-and-place's first leg
    for leg in picks:
        on, off = grasp_on_object(leg.scene, leg.object_name, leg.labels.target_world)
        assert on, f"{leg.leg_id}: {100 * off:.1f} cm outside {leg.object_name}"

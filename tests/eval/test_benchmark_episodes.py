"""Benchmark episodes on real smoke scenes: the oracle succeeds, bad goals fail with the right reason
and stage, chained legs and held objects are built as documented."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from unilm_nav.eval.attribution import diagnose, first_wrong_stage
from unilm_nav.eval.baselines import get_baseline
from unilm_nav.eval.execute import execute_leg
from unilm_nav.eval.scoring import score_episode


def test_oracle_succeeds_on_every_stretch_smoke_cell(smoke_episodes):
    oracle = get_baseline("oracle")
    for cell, episode in smoke_episodes.items():
        outcome = score_episode(episode, oracle.goals(list(episode.legs)), "oracle")
        assert outcome.success, (cell, outcome.failure_stage, outcome.failure_reason)
        assert outcome.failure_stage is None
        rows = outcome.legs
        assert all(r["view_correct"] and r["affordance_hit"] and r["pose_feasible"] for r in rows), rows
        assert all(
            r["affordance_pixel_error"] == 0.0 and r["pose_distance_to_feasible"] < 2e-3 for r in rows
        )  # poses_world is rounded to 1 mm
    chained = score_episode(
        smoke_episodes["pick_and_place"], oracle.goals(list(smoke_episodes["pick_and_place"].legs)), "oracle"
    )
    assert (chained.find_obj, chained.pick, chained.find_rec, chained.place) == (True, True, True, True)


def _oracle_goal(leg):
    return get_baseline("oracle").goals([leg])[0]


def _fails(leg, goal, stage, words):
    execution = execute_leg(leg, goal)
    assert not execution.success
    found, reason = first_wrong_stage(leg, goal, diagnose(leg, goal), execution)
    assert found == stage and words in reason, (found, reason, execution.reason)
    return execution


def test_bad_pick_poses_fail_with_the_right_reason(smoke_episodes):
    leg = smoke_episodes["pick"].legs[0]
    goal = _oracle_goal(leg)
    robot = leg.episode.robot_config
    receptacle = leg.scene.info.entity(leg.receptacle_name)
    inside_table = (*receptacle.position[:2], goal.pose_world[2])
    _fails(leg, dataclasses.replace(goal, pose_world=inside_table), "base_pose", "footprint inside furniture")
    x, y, theta = goal.pose_world
    target = np.asarray(goal.target_world[:2])
    away = np.array([x, y]) - target
    far = target + away / np.linalg.norm(away) * (np.linalg.norm(away) + robot.arm.max_reach)
    far_pose = (float(far[0]), float(far[1]), theta)
    execution = execute_leg(leg, dataclasses.replace(goal, pose_world=far_pose))
    if execution.reached:  # the far spot is free: the arm cannot reach from there
        _fails(leg, dataclasses.replace(goal, pose_world=far_pose), "base_pose", "IK cannot reach")
    facing_away = (x, y, theta + math.pi)
    _fails(leg, dataclasses.replace(goal, pose_world=facing_away), "base_pose", "IK cannot reach")
    above = (*goal.target_world[:2], goal.target_world[2] + 0.3)
    _fails(leg, dataclasses.replace(goal, target_world=above), "affordance", "not on the target")


def test_place_point_off_the_edge_falls_and_is_an_affordance_error(smoke_episodes):
    leg = smoke_episodes["place"].legs[0]
    goal = _oracle_goal(leg)
    surface = leg.scene.info.entity(leg.receptacle_name).surface
    held_radius = leg.rendered.approach.target.held_radius
    # Slide the point along the arm's line toward the robot until the held object's centre is past the
    # edge, and the robot back with it (same arm reach): the released object tips off the edge.
    point = np.asarray(goal.target_world)
    toward = np.asarray(goal.pose_world[:2]) - point[:2]
    toward /= np.linalg.norm(toward)
    t = next(
        t for t in np.arange(0.0, 1.0, 0.005) if not surface.rect.contains((point[:2] + t * toward)[None])[0]
    )
    shift = (t + held_radius + 0.02) * toward
    off = (*(point[:2] + shift), float(surface.height))
    pose = (*(np.asarray(goal.pose_world[:2]) + shift), goal.pose_world[2])
    execution = _fails(
        leg, dataclasses.replace(goal, target_world=off, pose_world=pose), "affordance", "valid region"
    )
    assert execution.reached and execution.details.get("placed"), execution.reason
    assert "fell off" in execution.reason


def test_wrong_view_is_attributed_to_view_selection(smoke_episodes):
    for episode in smoke_episodes.values():
        leg = episode.legs[0]
        scores = leg.labels.view.scores
        bad = [k for k, s in enumerate(scores) if s < 0.8 * max(scores)]
        if not bad:
            continue
        goal = dataclasses.replace(_oracle_goal(leg), view=bad[0], pose_world=(*leg.start_pose[:2], 0.0))
        execution = execute_leg(leg, goal)
        stage, reason = first_wrong_stage(leg, goal, diagnose(leg, goal), execution)
        assert stage == "view_selection" and "not acceptable" in reason
        return
    pytest.skip("every view of every smoke episode is acceptable")


def test_chained_place_leg_carries_the_picked_object(smoke_episodes):
    pick, place = smoke_episodes["pick_and_place"].legs
    assert place.object_name == pick.object_name and place.receptacle_name != pick.receptacle_name
    carried = place.scene.info.entity(pick.object_name)
    assert (
        carried.support is None and carried.position[0] > place.scene.info.room.x_max
    )  # parked, off its table
    assert (
        place.episode.task.kind == "place" and pick.episode.task.object_name in place.episode.task.object_name
    )
    assert place.rendered.approach.start == pytest.approx(pick.labels.base_pose.pose_world[:2])


def test_place_episode_holds_the_replayed_object(smoke_episodes, settings):
    from unilm_nav.eval.held_object import check_replay

    leg = smoke_episodes["place"].legs[0]
    held = leg.scene.info.entity(leg.object_name)
    target = leg.rendered.approach.target
    from unilm_nav.data_gen.approach import object_words

    assert object_words(held.colour, held.category) == target.object_words and held.mass > 0
    assert math.hypot(*held.half_extents[:2]) == pytest.approx(target.held_radius)
    wrong = dataclasses.replace(target, held_radius=target.held_radius + 0.01)
    from unilm_nav.data_gen.scenes.catalog import OBJECTS

    kind = next(k for k in OBJECTS if k.category == held.category)
    from unilm_nav.data_gen.scenes.parts import Shape

    with pytest.raises(RuntimeError, match="changed how it draws"):
        check_replay(wrong, kind, held.colour, Shape((), tuple(held.half_extents)))


def test_random_baseline_is_seeded_by_the_leg(smoke_episodes):
    legs = list(smoke_episodes["pick"].legs)
    random = get_baseline("random")
    assert random.goals(legs) == random.goals(legs)

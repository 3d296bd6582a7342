"""The pose-feasibility diagnostic (``attribution.pose_check``) asks the scorer's own arm check: the same
IK, the same tolerance, at the same hand point (a place's release point above the target), so a pose it
calls feasible is one the execution can reach, and the reverse (issue 24, weak spot of session 16).

The goal pose is moved straight back from the target, so the reach grows by exactly the distance moved,
to just inside the arm's reach, 7 mm past it (inside the scorer's 1 cm IK tolerance, outside IK's own
5 mm default, which the diagnostic used before), and well past it. The drive is taken as done (the
diagnostic's first check, tested elsewhere), so only the arm part is compared."""

from __future__ import annotations

import dataclasses
import types

import numpy as np
import pytest
from unilm_nav.data_gen.motion_check import LegChecks, hand_point
from unilm_nav.engine.geometry import world_to_base
from unilm_nav.engine.geometry.frames import base_pose_to_matrix
from unilm_nav.engine.geometry.ik import solve_position_ik
from unilm_nav.eval.attribution import pose_check
from unilm_nav.eval.baselines import get_baseline

DRIVEN = types.SimpleNamespace(success=True, reason="")
BEYOND_REACH_M = (-0.02, 0.007, 0.05)


def _moved_back(goal, robot, hand_world, beyond: float):
    """``goal`` with its base moved along the floor, heading kept, until the hand point lies ``beyond``
    metres past the arm's maximum reach (negative: inside it)."""
    pose = np.asarray(goal.pose_world, dtype=np.float64)
    hand_base = world_to_base(base_pose_to_matrix(*pose), hand_world)
    shoulder_world = base_pose_to_matrix(*pose) @ np.append(robot.arm.shoulder, 1.0)
    away = shoulder_world[:2] - np.asarray(hand_world)[:2]
    away /= np.linalg.norm(away)
    shift = robot.arm.max_reach + beyond - robot.reach_of(hand_base)
    moved = (pose[0] + shift * away[0], pose[1] + shift * away[1], pose[2])
    return dataclasses.replace(goal, pose_world=moved)


@pytest.mark.parametrize("cell", ["pick", "place"])
def test_the_diagnostic_agrees_with_the_scorers_arm_check(smoke_episodes, cell):
    leg = smoke_episodes[cell].legs[0]
    robot = leg.episode.robot_config
    target = leg.rendered.approach.target
    checks = LegChecks.of_target(leg.scene, robot, target)
    goal = get_baseline("oracle").goals([leg])[0]
    half_height = target.object_half_height if leg.kind == "place" else 0.0
    hand_world = hand_point(leg.kind, goal.target_world, half_height)
    verdicts = []
    for beyond in BEYOND_REACH_M:
        moved = _moved_back(goal, robot, hand_world, beyond)
        hand_base = world_to_base(base_pose_to_matrix(*moved.pose_world), hand_world)
        assert robot.reach_of(hand_base) == pytest.approx(robot.arm.max_reach + beyond, abs=1e-6)
        feasible, problem = pose_check(leg, moved, drive=DRIVEN)
        scorer = checks.arm(moved.pose_world, goal.target_world).ik.success
        assert feasible == scorer, (beyond, problem)
        verdicts.append(feasible)
        if beyond == 0.007:  # the old rule (IK's 5 mm default) would have said no here
            assert not solve_position_ik(robot, hand_base).success
    assert verdicts == [True, True, False]


def test_a_place_is_judged_at_the_release_point_not_the_target(smoke_episodes):
    """Past the reach at the release point (above the target) but not at the target itself: the old
    diagnostic asked IK for the target and called the pose feasible; the scorer's arm cannot release."""
    leg = smoke_episodes["place"].legs[0]
    robot = leg.episode.robot_config
    target = leg.rendered.approach.target
    goal = get_baseline("oracle").goals([leg])[0]
    release = hand_point("place", goal.target_world, target.object_half_height)
    assert release[2] > goal.target_world[2]  # the release point lies above the place point
    top_of_lift = robot.arm.kinematics.grasp_height_range(robot.arm)[1]
    lowered = np.asarray(goal.target_world, dtype=np.float64)
    lowered[2] = top_of_lift - (release[2] - goal.target_world[2]) / 2  # target reachable, release not
    lowered_goal = dataclasses.replace(goal, target_world=tuple(lowered))
    target_base = world_to_base(base_pose_to_matrix(*goal.pose_world), lowered)
    assert solve_position_ik(robot, target_base, tolerance_m=0.01).success  # the target itself is reachable
    feasible, problem = pose_check(leg, lowered_goal, drive=DRIVEN)
    checks = LegChecks.of_target(leg.scene, robot, target)
    assert feasible is False and "IK cannot reach" in problem
    assert checks.arm(goal.pose_world, lowered).ik.success is False

"""Issue 24, items 2 and 3, on real scenes: the scorer's arm check is the labeller's posed-arm MuJoCo
check (no more shoulder-to-point ray), and robot–scene collisions along the drive and along the arm's
motion from stow fail the leg, naming the entity. Each test fails on the ray-and-footprint scorer."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from unilm_nav.data_gen.scenes import build_scene, occupancy_grid
from unilm_nav.engine.geometry import heading_to_face
from unilm_nav.engine.pose_check import footprint_collides
from unilm_nav.engine.robots import get_robot
from unilm_nav.eval.baselines import get_baseline
from unilm_nav.eval.episodes import EpisodeSettings, regenerate
from unilm_nav.eval.execute import execute_leg
from unilm_nav.eval.manipulation import check_pick
from unilm_nav.eval.scoring import score_episode
from unilm_nav.eval.splits import get_split


@pytest.mark.parametrize("key", ["test/b2z1/pick/room/124", "test/b2z1/pick/room/156"])
def test_the_oracle_picks_where_the_ray_clipped_furniture_but_the_posed_arm_is_clear(key):
    """The issue's two legs: the labeller's posed arm was clear, the old scorer's straight shoulder ->
    point ray clipped a cabinet / counter edge. Now one check decides both, so the label succeeds,
    and the execution records the arm motion it checked."""
    spec = next(s for s in get_split("test") if s.key == key)
    episode = regenerate(spec, EpisodeSettings())
    outcome = score_episode(episode, get_baseline("oracle").goals(list(episode.legs)), "oracle")
    assert outcome.success, (outcome.failure_stage, outcome.failure_reason)
    execution = outcome.legs[0]["execution"]
    assert execution["arm_collisions"]["steps"] > 1 and execution["arm_collisions"]["contacts"] == 0
    assert execution["drive_collisions"]["steps"] > 1 and execution["drive_collisions"]["contacts"] == 0


def _without(leg, entity: str):
    """``leg`` with ``entity`` left off the occupancy grid the drive is planned on (MuJoCo still has it)."""
    info = leg.scene.info
    grid = occupancy_grid(
        dataclasses.replace(info, entities=tuple(e for e in info.entities if e.name != entity))
    )
    rendered = dataclasses.replace(leg.rendered, grid=grid)
    return dataclasses.replace(leg, labelled=dataclasses.replace(leg.labelled, rendered=rendered))


def test_a_drive_through_furniture_fails_naming_it_where_the_grid_saw_nothing(smoke_episodes):
    """The true grid is conservative, so the planner's disc keeps the base off everything on it; what
    the 2-D check cannot see is what is not on its map. Leave one piece of furniture off the map: the
    planner drives through it, the footprint checks pass, and the MuJoCo sweep fails the leg at
    base_pose naming it."""
    from unilm_nav.data_gen.navigation import NoPathError, plan_path

    leg = smoke_episodes["pick"].legs[0]
    robot = leg.episode.robot_config
    start = np.asarray(leg.start_pose)
    goal = get_baseline("oracle").goals([leg])[0]
    tried = []
    for entity in leg.scene.info.entities:
        if entity.role not in ("receptacle", "obstacle") or entity.footprint is None:
            continue
        doctored = _without(leg, entity.name)
        centre = np.asarray(entity.footprint.centre)
        beyond = centre + (centre - start[:2]) / np.linalg.norm(centre - start[:2]) * (
            max(entity.footprint.half_size) + 0.6
        )
        pose = (float(beyond[0]), float(beyond[1]), float(start[2]))
        try:
            path = plan_path(doctored.rendered.grid, start[:2], beyond, robot.agent_radius)
        except NoPathError:
            continue
        if footprint_collides(doctored.rendered.grid, pose, robot.footprint_length, robot.footprint_width):
            continue
        tried.append(entity.name)
        execution = execute_leg(doctored, dataclasses.replace(goal, pose_world=pose))
        assert not execution.reached and execution.stage == "base_pose", execution
        assert entity.name in execution.reason and "while driving" in execution.reason
        collisions = execution.details["drive_collisions"]
        assert entity.name in collisions["entities"] and collisions["colliding_steps"] >= 1
        assert collisions["steps"] >= path.length / 0.05
        return
    pytest.fail(f"no furniture of the smoke scene lies on a plannable straight drive ({tried})")


def test_an_arm_motion_from_stow_that_sweeps_through_a_desk_top_fails():
    """A cup under a desk, reached by the B2+Z1 from in front: the IK pose itself is clear (the arm
    comes in under the top, the gripper may touch the cup), but the arm's motion from its stowed
    home pose comes down through the top. The old scorer's shoulder -> point ray passed under it."""
    from unilm_nav.data_gen.scenes.catalog import OBJECTS
    from unilm_nav.eval.held_object import add_free_object

    robot = get_robot("b2z1")
    scene = build_scene("room", 0, 14)
    desk = next(e for e in scene.info.receptacles if e.category == "desk")
    cup = next(k for k in OBJECTS if k.category == "cup")
    u = np.array([1.0, 0.0])  # the desk's +x side, which faces open floor in this scene
    edge = next(
        r
        for r in np.arange(0.0, 2.0, 0.01)
        if not desk.footprint.contains((desk.position[:2] + r * u)[None])[0]
    )
    point = np.array([*(np.asarray(desk.position[:2]) + (edge - 0.05) * u), desk.surface.height - 0.12])
    xy = point[:2] + 0.7 * u
    pose = (float(xy[0]), float(xy[1]), heading_to_face(xy, point[:2], robot.arm.mount_angle))
    assert not footprint_collides(
        occupancy_grid(scene.info), pose, robot.footprint_length, robot.footprint_width
    )
    with_cup = add_free_object(
        scene, "held_red_cup", cup, "red", cup.build(np.random.default_rng(0), "red"), point
    )

    result = check_pick(with_cup, robot, pose, point, "held_red_cup")
    assert not result.success and result.details["stage"] == "manipulation"
    assert "desk" in result.reason and "from stow" in result.reason
    assert result.details["arm_collisions"]["colliding_steps"] >= 3
    from unilm_nav.data_gen.motion_check import ARM_PARTS, LegChecks

    checks = LegChecks.of_target(with_cup, robot, _pick_target("held_red_cup"))
    arm = checks.arm(pose, point)
    final = dict(zip(arm.ik.joint_names, arm.ik.q))
    assert checks.checker.contacts(pose, final, ("held_red_cup",), ARM_PARTS) == []  # the pose alone: clear
    assert math.isclose(arm.motion.deepest_m, result.details["arm_collisions"]["deepest_m"], abs_tol=1e-4)


def _pick_target(entity: str):
    from unilm_nav.data_gen.approach import Target

    return Target("pick", entity, "desk", "red cup", "desk", (0.0, 0.0, 0.0), 0.0, 0.0)

"""The shared robot–scene checks (``data_gen.motion_check``, ``arm_clearance``) on real scenes: the
stowed robot fits the disc it is planned with, the motions are sampled as documented, the one
penetration threshold decides, and the held object and the base are bodies that collide."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from unilm_nav.data_gen.arm_clearance import (
    PENETRATION_TOLERANCE,
    HeldObject,
    RobotSceneChecker,
    place_carry_point,
)
from unilm_nav.data_gen.motion_check import (
    ARM_STEP,
    DRIVE_STEP,
    LegChecks,
    arm_configurations,
    drive_poses,
    stow_configuration,
)
from unilm_nav.data_gen.navigation import Path
from unilm_nav.data_gen.robot_model import robot_spec, set_configuration
from unilm_nav.data_gen.scenes import build_scene
from unilm_nav.engine.geometry.ik import solve_position_ik
from unilm_nav.engine.robots import get_robot, robot_names


@pytest.fixture(scope="module")
def scene():
    return build_scene("room", 0, 3)


def _horizontal_reach(model, data, geom: int) -> float:
    """The farthest a geom's bounding box reaches from the world z axis (m)."""
    centre, half = model.geom_aabb[geom][:3], model.geom_aabb[geom][3:]
    R = data.geom_xmat[geom].reshape(3, 3)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half + centre
    world = corners @ R.T + data.geom_xpos[geom]
    return float(np.hypot(world[:, 0], world[:, 1]).max())


@pytest.mark.parametrize("robot_name", robot_names())
def test_the_stowed_robot_fits_the_disc_it_is_planned_with(robot_name):
    """The planner keeps a disc of ``agent_radius`` free along a drive; the stowed arm, and a held
    object of 5 cm radius in its gripper, stay inside it (Stretch folds its gripper over the base)."""
    robot = get_robot(robot_name)
    spec, names = robot_spec(robot)
    model = spec.compile()
    data = mujoco.MjData(model)
    stow = stow_configuration(robot)
    set_configuration(model, data, names, (0.0, 0.0, 0.0), tuple(stow), tuple(stow.values()))
    mujoco.mj_kinematics(model, data)
    for name in names.arm_geoms + names.base_geoms:
        assert _horizontal_reach(model, data, model.geom(name).id) <= robot.agent_radius + 1e-9, name
    grasp = data.site(names.grasp_site).xpos
    assert math.hypot(grasp[0], grasp[1]) + 0.05 <= robot.agent_radius
    assert grasp[2] > robot.body_height  # a held object rides above the body


def test_drive_samples_are_at_most_a_step_apart_and_turn_the_short_way():
    robot = get_robot("stretch")
    path = Path(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.52]]), 1.52)
    start, goal = (0.0, 0.0, math.radians(170)), (1.0, 0.52, math.radians(-170))
    poses = drive_poses(robot, start, goal, path)
    np.testing.assert_allclose(poses[0], start, atol=1e-12)
    np.testing.assert_allclose(poses[-1][:2], goal[:2], atol=1e-12)
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    assert steps.max() <= DRIVE_STEP + 1e-9
    turns = np.diff(poses[:, 2])
    assert (turns > 0).all() and poses[-1, 2] == pytest.approx(math.radians(190))  # +20 deg, not -340
    in_place = drive_poses(robot, (2.0, 1.0, 0.0), (2.0, 1.0, math.pi / 2), None)
    assert np.ptp(in_place[:, :2], axis=0).max() == 0.0
    assert np.diff(in_place[:, 2]).max() * robot.agent_radius <= DRIVE_STEP + 1e-9


@pytest.mark.parametrize("robot_name", robot_names())
def test_the_arm_moves_from_stow_to_the_ik_solution_in_small_steps(robot_name):
    robot = get_robot(robot_name)
    ik = solve_position_ik(robot, robot.reach_point(0.75, 0.75), tolerance_m=0.01)
    assert ik.success
    target = dict(zip(ik.joint_names, ik.q))
    samples = arm_configurations(robot, target)
    assert {k: v for k, v in samples[0].items() if k != "base_yaw"} == stow_configuration(robot)
    assert all(samples[-1][k] == pytest.approx(v) for k, v in target.items())
    spec, names = robot_spec(robot)
    model = spec.compile()
    data = mujoco.MjData(model)
    points = []
    for q in samples:
        set_configuration(model, data, names, (0.0, 0.0, 0.0), tuple(q), tuple(q.values()))
        mujoco.mj_kinematics(model, data)
        points.append(data.site(names.grasp_site).xpos.copy())
    assert np.linalg.norm(np.diff(points, axis=0), axis=1).max() <= ARM_STEP + 1e-6


def test_a_contact_counts_only_past_the_one_penetration_threshold(scene):
    """The base box against a wall: 3 mm into it is touching, 8 mm is a collision, named and measured."""
    robot = get_robot("stretch")
    checker = RobotSceneChecker(scene, robot)
    wall = scene.info.entity("wall_east")
    face = wall.footprint.centre[0] - wall.footprint.half_size[0]  # the wall's room-side face (x)
    stow = stow_configuration(robot)
    room = scene.info.room
    y = next(  # a stretch of the wall with nothing else within 10 cm of the base
        y
        for y in np.linspace(room.y_min + 0.3, room.y_max - 0.3, 60)
        if not checker.contacts((face - robot.footprint_length / 2 - 0.1, y, 0.0), stow)
        and {c.entity for c in checker.contacts((face - robot.footprint_length / 2 + 0.05, y, 0.0), stow)}
        == {"wall_east"}
    )
    for into, counts in ((PENETRATION_TOLERANCE - 0.002, False), (PENETRATION_TOLERANCE + 0.003, True)):
        pose = (face - robot.footprint_length / 2 + into, y, 0.0)
        found = checker.contacts(pose, stow)
        assert bool(found) is counts, (into, found)
    assert {(c.part, c.entity) for c in found} == {("base", "wall_east")}
    assert max(c.depth_m for c in found) == pytest.approx(PENETRATION_TOLERANCE + 0.003, abs=1e-6)
    assert checker.contacts(pose, stow, parts=("arm", "held")) == []


def test_the_held_object_is_checked_where_it_is_released(scene):
    """Releasing 5 cm below a table top: the gripper stays above the top, the held object's bounding
    cylinder goes into it; a pick at the same spot (nothing held) is clear."""
    robot = get_robot("stretch")
    table = next(e for e in scene.info.receptacles if e.surface is not None and e.surface.height > 0.3)
    held = HeldObject(radius=0.04, half_height=0.1)
    reach = robot.reach_point(0.75, float(table.surface.height))
    point = np.array([*table.surface.centre[:2], table.surface.height - 0.05])
    place = LegChecks(RobotSceneChecker(scene, robot, held), robot, "place", (), held.half_height)
    pick = LegChecks(RobotSceneChecker(scene, robot), robot, "pick", ())
    distance = float(np.hypot(*reach[:2]))
    for bearing in np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False):
        xy = point[:2] - distance * np.array([math.cos(bearing), math.sin(bearing)])
        pose = (float(xy[0]), float(xy[1]), bearing - robot.arm.mount_angle)
        release = place_carry_point(point, held.half_height)
        if pick.arm(pose, release).motion is None or not pick.arm(pose, release).motion.clear:
            continue  # the arm alone meets something here: not the case this test is about
        arm = place.arm(pose, point)
        assert not arm.motion.clear and arm.motion.first.part == "held"
        assert table.name in arm.motion.entities
        return
    pytest.fail("no bearing around the table leaves the arm alone clear")

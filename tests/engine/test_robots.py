"""Robot registry: one contract over every robot, then per-robot kinematics (IK, FK, limits)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from unilm_nav.engine.geometry import heading_to_face, project_point, rigid_transform_problem, transform_point
from unilm_nav.engine.geometry.frames import base_pose_to_matrix, invert_pose
from unilm_nav.engine.geometry.ik import solve_position_ik
from unilm_nav.engine.geometry.serial_arm import forward_kinematics, serial_arm_urdf
from unilm_nav.engine.robots import UnknownRobotError, _num, get_robot, robot_names

ROBOTS = robot_names()


def _assert_within_limits(robot, result):
    q = dict(zip(result.joint_names, result.q))
    arm = robot.arm
    if arm.kind == "telescoping":
        assert arm.lift_range[0] - 1e-9 <= q["lift"] <= arm.lift_range[1] + 1e-9
        assert arm.extension_range[0] - 1e-9 <= q["extension"] <= arm.extension_range[1] + 1e-9
    else:
        for joint in arm.serial.joints:
            assert joint.lower - 1e-9 <= q[joint.name] <= joint.upper + 1e-9, joint.name


# --- registry-wide contract ------------------------------------------------------------------------


def test_registry_has_the_two_robots_and_typos_list_valid_names():
    assert set(ROBOTS) == {"stretch", "b2z1"}
    with pytest.raises(UnknownRobotError, match=r"valid names: b2z1, stretch.*Did you mean 'stretch'"):
        get_robot("strech")


@pytest.mark.parametrize("name", ROBOTS)
def test_camera_mount_is_rigid_above_the_floor_and_sized(name):
    robot = get_robot(name)
    T = robot.T_base_cam()
    assert rigid_transform_problem(T) is None
    assert 0.2 < T[2, 3] < 2.0
    assert T[2, 2] < 0  # the optical axis points down (tilted camera)
    assert robot.camera.yaw != 0.0 or T[0, 2] > 0  # a forward camera looks along base +x
    K = robot.intrinsics()
    assert (K.width, K.height) == (robot.camera.width, robot.camera.height)


@pytest.mark.parametrize("name", ROBOTS)
def test_floor_ahead_projects_below_the_image_centre(name):
    """The camera is pitched down: nearer floor appears lower in the image, farther floor higher."""
    robot = get_robot(name)
    T_cam_base = invert_pose(robot.T_base_cam())
    K = robot.intrinsics()
    h, x0 = robot.camera.position[2], robot.camera.position[0]
    axis_hits_floor = x0 + h / math.tan(-robot.camera.tilt)
    u_near, v_near = project_point(transform_point(T_cam_base, [x0 + 0.7 * (axis_hits_floor - x0), 0, 0]), K)
    u_far, v_far = project_point(transform_point(T_cam_base, [axis_hits_floor + 2.0, 0, 0]), K)
    assert K.contains(u_near, v_near) and v_near > K.height / 2
    assert v_far < K.height / 2
    assert u_near == pytest.approx(K.width / 2) and u_far == pytest.approx(K.width / 2)
    # A floor point to the robot's left appears on the image's left.
    u_left, _ = project_point(transform_point(T_cam_base, [axis_hits_floor, 0.3, 0]), K)
    assert u_left < K.width / 2


@pytest.mark.parametrize("name", ROBOTS)
def test_describe_states_the_numbers_in_metres_and_radians(name):
    robot = get_robot(name)
    text = robot.describe()
    for value in (
        robot.arm.max_reach,
        robot.arm.min_reach,
        robot.footprint_length,
        robot.footprint_width,
        robot.camera.position[2],
        robot.arm.mount_angle,
    ):
        assert _num(value) in text, value
    assert " m " in text and " rad" in text and "deg" not in text
    assert 200 < len(text) < 1200
    json.dumps(robot.to_dict())


@pytest.mark.parametrize("name", ROBOTS)
def test_manipulation_direction_and_facing_agree(name):
    robot = get_robot(name)
    assert np.linalg.norm(robot.manipulation_direction) == pytest.approx(1.0)
    target = np.array([3.0, -1.0, 0.8])
    start = (1.0, 1.0)
    yaw = heading_to_face(start, target[:2], robot.arm.mount_angle)
    p_base = transform_point(invert_pose(base_pose_to_matrix(*start, yaw)), target)
    along = p_base[:2] / np.linalg.norm(p_base[:2])
    np.testing.assert_allclose(along, robot.manipulation_direction[:2], atol=1e-9)


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("fraction", [0.7, 0.75, 0.8])
def test_ik_reaches_the_labelling_band(name, fraction):
    robot = get_robot(name)
    target = robot.reach_point(fraction)
    assert robot.reach_of(target) == pytest.approx(fraction * robot.arm.max_reach)
    result = solve_position_ik(robot, target)
    assert result.success, result.message
    assert result.error_m < 0.005
    _assert_within_limits(robot, result)


@pytest.mark.parametrize("name", ROBOTS)
def test_ik_fails_too_far_and_too_high(name):
    robot = get_robot(name)
    far = solve_position_ik(robot, robot.reach_point(1.1))
    assert not far.success and far.error_m > 0.02 and "tolerance" in far.message
    _assert_within_limits(robot, far)
    high = robot.reach_point(0.75)
    high[2] = robot.grasp_height_range()[1] + 0.3
    assert not solve_position_ik(robot, high).success


@pytest.mark.parametrize("name", ROBOTS)
def test_ik_with_base_rotation_reaches_a_target_behind(name):
    robot = get_robot(name)
    behind = -robot.reach_point(0.75)  # mirrored through the base origin: behind the arm side
    behind[2] = robot.reach_point(0.75)[2]
    result = solve_position_ik(robot, behind, rotate_base=True)
    assert result.success, result.message
    assert abs(abs(result.q[0]) - math.pi) < 0.2  # it turned around
    _assert_within_limits(robot, result)


# --- stretch: closed form ----------------------------------------------------------------------------


def test_stretch_closed_form_numbers():
    robot = get_robot("stretch")
    lateral = 0.15 + 0.235 + 0.30  # shoulder offset + standoff + 0.30 m of extension
    result = solve_position_ik(robot, [0.0, -lateral, 0.8])
    assert result.success and result.joint_names == ("base_yaw", "lift", "extension")
    assert result.q == pytest.approx((0.0, 0.8, 0.30))
    ahead = solve_position_ik(robot, [lateral, 0.0, 0.8])  # in front: needs a quarter turn left
    assert not ahead.success
    turned = solve_position_ik(robot, [lateral, 0.0, 0.8], rotate_base=True)
    assert turned.success and turned.q == pytest.approx((math.pi / 2, 0.8, 0.30))


# --- b2z1: serial arm, Pinocchio model from generated URDF ----------------------------------------


MENAGERIE_Z1_LIMITS = {  # unitree_z1/z1.xml, radians
    "joint1": (-2.61799, 2.61799),
    "joint2": (0.0, 2.96706),
    "joint3": (-2.87979, 0.0),
    "joint4": (-1.51844, 1.51844),
    "joint5": (-1.3439, 1.3439),
    "joint6": (-2.79253, 2.79253),
}


def test_b2z1_joint_limits_are_menageries():
    arm = get_robot("b2z1").arm.serial
    assert {j.name: (j.lower, j.upper) for j in arm.joints} == MENAGERIE_Z1_LIMITS
    assert math.hypot(0.218, 0.057) == pytest.approx(0.225, abs=1e-3)  # forearm
    assert abs(arm.joints[2].origin_xyz[0]) == 0.35  # upper arm


def test_b2z1_pinocchio_urdf_matches_numpy_fk_and_max_reach():
    pin = pytest.importorskip("pinocchio")
    robot = get_robot("b2z1")
    arm = robot.arm.serial
    model = pin.buildModelFromXML(serial_arm_urdf(arm))
    data = model.createData()
    frame = model.getFrameId("grasp_center")
    rng = np.random.default_rng(1)
    reaches = []
    for _ in range(300):
        q = rng.uniform(arm.lower, arm.upper)
        pin.framesForwardKinematics(model, data, q)
        p = data.oMf[frame].translation
        np.testing.assert_allclose(p, forward_kinematics(arm, q), atol=1e-9)
        reaches.append(robot.reach_of(p))
    assert max(reaches) <= robot.arm.max_reach + 0.005
    # Arm straight up: elbow at its limit, wrist lined up with the forearm's 0.057 m offset.
    straight = np.array([0.0, math.pi / 2, -2.87979, -math.atan2(0.057, 0.218), 0.0, 0.0])
    assert robot.reach_of(forward_kinematics(arm, straight)) == pytest.approx(robot.arm.max_reach, abs=0.005)


def test_b2z1_ik_recovers_random_reachable_points():
    robot = get_robot("b2z1")
    arm = robot.arm.serial
    rng = np.random.default_rng(7)
    solved = 0
    for _ in range(20):
        target = forward_kinematics(arm, rng.uniform(arm.lower, arm.upper))
        result = solve_position_ik(robot, target)
        _assert_within_limits(robot, result)
        solved += result.success
    assert solved >= 19  # DLS with restarts; a target at a joint-limit corner may be missed

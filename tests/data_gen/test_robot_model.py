"""Registry-wide: every robot in MuJoCo matches the engine's config (camera, grasp centre under IK,
joint units), and the arm–scene check finds real collisions in a real scene."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from unilm_nav.data_gen.arm_clearance import RobotSceneChecker, place_carry_point
from unilm_nav.data_gen.robot_model import add_robot, robot_spec, set_configuration
from unilm_nav.data_gen.scenes import build_scene
from unilm_nav.engine.geometry import base_pose_to_matrix, heading_to_face
from unilm_nav.engine.geometry.frames import mujoco_camera_rotation_to_opencv
from unilm_nav.engine.geometry.ik import solve_position_ik
from unilm_nav.engine.geometry.serial_arm import forward_kinematics
from unilm_nav.engine.robots import get_robot, robot_names


def _compiled(robot_name: str, degree: bool | None = None):
    """The robot alone, compiled; ``degree`` sets the compiler's angle unit *before* the robot is
    added (hinge ranges are read in that unit at compile time: the pitfall ``add_robot`` handles)."""
    if degree is None:
        spec, names = robot_spec(get_robot(robot_name))
    else:
        spec = mujoco.MjSpec()
        spec.compiler.degree = degree
        names = add_robot(spec, get_robot(robot_name))
    model = spec.compile()
    return model, mujoco.MjData(model), names


@pytest.mark.parametrize("robot_name", robot_names())
def test_camera_is_where_the_config_puts_it(robot_name):
    robot = get_robot(robot_name)
    model, data, names = _compiled(robot_name)
    pose = (1.3, -0.7, 2.1)
    set_configuration(model, data, names, pose, (), ())
    mujoco.mj_forward(model, data)  # mj_kinematics alone does not place cameras
    T = base_pose_to_matrix(*pose) @ robot.T_base_cam()
    camera = data.cam(names.camera)
    np.testing.assert_allclose(camera.xpos, T[:3, 3], atol=1e-9)
    np.testing.assert_allclose(
        mujoco_camera_rotation_to_opencv(camera.xmat.reshape(3, 3)), T[:3, :3], atol=1e-9
    )
    assert model.cam(names.camera).fovy[0] == pytest.approx(math.degrees(robot.camera.fovy))


@pytest.mark.parametrize("robot_name", robot_names())
@pytest.mark.parametrize("fraction", [0.35, 0.75, 0.95])
def test_grasp_centre_under_ik_is_the_target(robot_name, fraction):
    """MuJoCo's forward kinematics of the IK solution put the grasp site on the IK target: the same
    arm in both descriptions (slide joints in metres, the extension shared by the segments)."""
    robot = get_robot(robot_name)
    model, data, names = _compiled(robot_name)
    low, high = robot.grasp_height_range()
    for height in np.linspace(max(low, 0.2), min(high, 1.2), 4):
        target = robot.reach_point(fraction, float(height))
        ik = solve_position_ik(robot, target, rotate_base=True, tolerance_m=0.005)
        if not ik.success:
            continue
        pose = (0.4, 0.9, -0.6)
        set_configuration(model, data, names, pose, ik.joint_names, ik.q)
        mujoco.mj_kinematics(model, data)
        expected = (base_pose_to_matrix(*pose) @ np.append(target, 1.0))[:3]
        np.testing.assert_allclose(data.site(names.grasp_site).xpos, expected, atol=6e-3)


@pytest.mark.parametrize("robot_name", robot_names())
def test_joint_ranges_are_the_configs_in_si_units_whatever_the_compiler_angle(robot_name):
    robot = get_robot(robot_name)
    in_degrees, _, names = _compiled(robot_name, degree=True)
    in_radians, _, _ = _compiled(robot_name, degree=False)
    np.testing.assert_allclose(in_degrees.jnt_range, in_radians.jnt_range, atol=1e-9)
    arm = robot.arm
    if arm.kind == "telescoping":
        assert tuple(in_degrees.joint(names.arm_joints["lift"][0]).range) == pytest.approx(arm.lift_range)
        total = sum(in_degrees.joint(j).range[1] for j in names.arm_joints["extension"])
        assert total == pytest.approx(arm.extension_range[1])
    else:
        for joint in arm.serial.joints:
            limits = in_degrees.joint(names.arm_joints[joint.name][0]).range
            assert tuple(limits) == pytest.approx((joint.lower, joint.upper))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6))
def test_serial_arm_fk_matches_mujoco_anywhere_in_the_limits(fractions):
    robot = get_robot("b2z1")
    arm = robot.arm.serial
    q = arm.lower + np.asarray(fractions) * (arm.upper - arm.lower)
    model, data, names = _compiled("b2z1")
    set_configuration(model, data, names, (0.0, 0.0, 0.0), arm.joint_names, tuple(q))
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(data.site(names.grasp_site).xpos, forward_kinematics(arm, q), atol=1e-9)


def test_set_configuration_rejects_an_unknown_joint():
    model, data, names = _compiled("stretch")
    with pytest.raises(KeyError, match="wrist"):
        set_configuration(model, data, names, (0, 0, 0), ("wrist",), (0.1,))


def _facing_poses(robot, target, distance: float, count: int = 24) -> np.ndarray:
    bearings = np.linspace(0.0, 2.0 * math.pi, count, endpoint=False)
    xy = np.asarray(target[:2]) - distance * np.stack([np.cos(bearings), np.sin(bearings)], axis=1)
    return np.array([[*p, heading_to_face(p, target[:2], robot.arm.mount_angle)] for p in xy])


@pytest.fixture(scope="module")
def scene():
    return build_scene("room", 0, 3)


@pytest.mark.parametrize("robot_name", robot_names())
def test_the_arm_runs_into_the_target_unless_it_may_touch_it(scene, robot_name):
    """Reaching for an object from all around: without the pick's allowance the gripper's contact with
    the target counts; with it, some poses are clear (others meet walls or furniture)."""
    robot = get_robot(robot_name)
    checker = RobotSceneChecker(scene, robot)
    reachable = []
    for entity in scene.info.objects:
        reach = robot.reach_point(0.75, float(entity.position[2]))
        ik = solve_position_ik(robot, reach, tolerance_m=0.01)
        if ik.success:
            reachable.append((entity, reach, ik))
    assert reachable, "no object of this scene is at a height the arm reaches"
    target, reach, ik = reachable[0]
    point = np.asarray(target.position, dtype=np.float64)
    poses = _facing_poses(robot, point, float(np.hypot(*reach[:2])))
    strict = checker.colliding(poses, ik.joint_names, ik.q)
    allowed = checker.colliding(poses, ik.joint_names, ik.q, allowed=(target.name,))
    assert target.name in strict
    assert target.name not in allowed
    assert all(a is None for s, a in zip(strict, allowed) if s is None)  # allowing more adds no hit
    assert None in allowed


def test_an_arm_inside_furniture_collides_and_above_it_does_not(scene):
    robot = get_robot("stretch")
    checker = RobotSceneChecker(scene, robot)
    table = next(e for e in scene.info.receptacles if e.surface is not None and e.surface.height > 0.3)
    centre = np.array([*table.surface.centre[:2], table.surface.height])
    reach = robot.reach_point(0.75, float(centre[2]))
    distance = float(np.hypot(*reach[:2]))
    poses = _facing_poses(robot, centre, distance)
    inside = robot.reach_point(0.75, float(centre[2]) - 0.08)  # the arm 8 cm under the table top
    ik_inside = solve_position_ik(robot, inside, tolerance_m=0.01)
    hits = checker.colliding(poses, ik_inside.joint_names, ik_inside.q)
    assert hits.count(table.name) >= 1
    above = robot.reach_point(0.75, float(centre[2]) + 0.6)  # 60 cm above it: nothing on tables is that tall
    ik_above = solve_position_ik(robot, above, tolerance_m=0.01)
    clear = checker.colliding(poses, ik_above.joint_names, ik_above.q)
    assert table.name not in clear


def test_place_is_checked_where_the_object_is_released():
    point = place_carry_point((1.0, 2.0, 0.75), object_half_height=0.05)
    assert point.tolist() == pytest.approx([1.0, 2.0, 0.75 + 0.05 + 0.02])


def test_importing_the_labeller_first_still_renders_offscreen(tmp_path):
    """The labeller imports the robot model (and so MuJoCo) early; MuJoCo picks its GL backend on that
    first import, so the robot model must set MUJOCO_GL=egl before it, as the renderer does."""
    import subprocess
    import sys

    code = (
        "import os; os.environ.pop('MUJOCO_GL', None)\n"
        "import unilm_nav.data_gen.config\n"
        "from unilm_nav.data_gen.render import SceneRenderer\n"
        "from unilm_nav.data_gen.scenes import build_scene\n"
        "SceneRenderer(build_scene('room', 0, 0).model, 16, 16).close(); print('rendered')\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        env={k: v for k, v in __import__("os").environ.items() if k != "MUJOCO_GL"},
    )
    assert result.returncode == 0 and "rendered" in result.stdout, result.stderr[-2000:]

"""The engine's robots (``engine.robots``) as MuJoCo bodies, built with ``MjSpec`` from the same config.

Why a MuJoCo robot at all: the labeller and the benchmark's scorer must know whether the robot
passes through the scene (the arm, posed by IK or on its way there from stow, meeting a shelf above
the target or a neighbouring bottle; the base scraping furniture along a drive), and MuJoCo's
collision detection on the real scene geoms answers that exactly (``arm_clearance``,
``motion_check``). The kinematics come from the config, so the body tree is the engine's robot, not a second description of it:

- a planar base: slide x, slide y, hinge yaw (``<name>/base_x``, ``base_y``, ``base_yaw``), a box
  footprint ``footprint_length x footprint_width x body_height`` and the navigation camera
  ``<name>/nav_camera`` where ``CameraMount`` puts it (MuJoCo camera axes: x right, y up, looking
  down -z; fovy in degrees, as MuJoCo stores it);
- Stretch (``telescoping``): a lift (slide z, ``lift_range``, metres) carrying four telescoping
  segments (slides along the arm, each a quarter of ``extension_range``, as MuJoCo Menagerie's
  ``hello_robot_stretch`` splits the arm into ``joint_arm_l0..l3``) and a gripper ending at the grasp
  centre, ``gripper_offset`` past the arm's end;
- a serial arm (the Z1): one body per ``RevoluteJoint`` with the joint's origin and axis, a capsule to
  the next joint, the gripper to ``tool_offset``.

The slide-joint unit pitfall: MJCF's ``compiler angle="degree"`` (``MjSpec.compiler.degree``, True
by default) rescales *hinge* ranges only; slide ranges are metres either way. Hinge ranges are
written in whatever unit the spec's compiler uses, so a spec in degrees and one in radians give the
same model (tested). Site ``<name>/grasp_center`` is the point IK solves for; the tests check that
MuJoCo's forward kinematics put it where ``solve_position_ik`` says.

Stretch's wrist: the gripper hangs on a yaw hinge (``<name>/wrist_yaw``) at the arm's end. IK never
moves it (0: the gripper along the arm, where the grasp centre is ``gripper_offset`` past the end);
the stowed arm folds it back over the base (pi), as a real Stretch stows its gripper, so the
stowed robot fits its footprint (``motion_check.stow_configuration``).

Collision: every robot geom with a volume collides with the scene and never with another robot
geom (``contype`` 2, ``conaffinity`` 1 against the scene's 1/1): the arm's geoms (lift, segments,
links, gripper: ``arm_geoms``) and the base's (the footprint box from ``BASE_GROUND_CLEARANCE`` up
to ``body_height``, and Stretch's mast: ``base_geoms``), so the base can be swept along a drive in
MuJoCo (``motion_check``); the camera has no geom. Geoms are in group 4, which robot views
(groups 0-3) and the isolation render (5) do not draw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from unilm_nav.engine.offscreen import prepare_offscreen_rendering

prepare_offscreen_rendering()  # MuJoCo picks its GL backend on first import: labelling imports us early

import mujoco
import numpy as np
from unilm_nav.engine.geometry.frames import opencv_camera_rotation_to_mujoco

ROBOT_GROUP = 4
ARM_CONTYPE, ARM_CONAFFINITY = 2, 1
# m: the base's collision box starts this far above the floor, so standing on the floor plane is not
# a contact (the floor is a scene geom the arm may still hit)
BASE_GROUND_CLEARANCE = 0.01
TELESCOPING_SEGMENTS = 4
_RED, _GREY, _DARK = [0.8, 0.15, 0.1, 1.0], [0.6, 0.6, 0.62, 1.0], [0.15, 0.15, 0.17, 1.0]


@dataclass(frozen=True)
class RobotBodyNames:
    """Names of what ``add_robot`` made: base joints (x, y, yaw), arm joints (in IK's joint order, then
    Stretch's ``wrist_yaw``; a telescoping ``extension`` maps to several segment joints), the
    colliding arm and base geoms, camera and grasp site."""

    prefix: str
    base_joints: tuple[str, str, str]
    arm_joints: dict[str, tuple[str, ...]]
    arm_geoms: tuple[str, ...]
    camera: str
    grasp_site: str
    base_geoms: tuple[str, ...] = ()


def _quat_of_matrix(R: np.ndarray) -> list[float]:
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.asarray(R, dtype=np.float64).reshape(9))
    return quat.tolist()


def _body(parent, name: str, **kwargs):
    """A child body with a token inertia: the model is for kinematics and collision, never stepped."""
    return parent.add_body(name=name, mass=0.1, inertia=[1e-4, 1e-4, 1e-4], explicitinertial=True, **kwargs)


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def _hinge_range(spec: mujoco.MjSpec, lower: float, upper: float) -> list[float]:
    """Radians as the spec's compiler reads hinge ranges (module docstring: the unit pitfall)."""
    return [math.degrees(lower), math.degrees(upper)] if spec.compiler.degree else [lower, upper]


def _arm_geom(body, name: str, names: list[str], rgba=_RED, **kwargs) -> None:
    """A colliding robot geom (arm or base: ``names`` is the list that says which part it is)."""
    body.add_geom(
        name=name,
        group=ROBOT_GROUP,
        contype=ARM_CONTYPE,
        conaffinity=ARM_CONAFFINITY,
        density=0.0,
        rgba=rgba,
        **kwargs,
    )
    names.append(name)


_base_geom = _arm_geom  # the same collision classes; the base's names go to ``base_geoms``


def _add_telescoping_arm(spec, base, robot, prefix: str, tip_clearance: float, base_geoms: list[str]):
    arm = robot.arm
    geoms: list[str] = []
    lift = _body(base, f"{prefix}/lift_link", pos=list(arm.shoulder), quat=_yaw_quat(arm.mount_angle))
    lift.add_joint(
        name=f"{prefix}/lift",
        type=mujoco.mjtJoint.mjJNT_SLIDE,
        axis=[0, 0, 1],
        range=list(arm.lift_range),
        limited=mujoco.mjtLimited.mjLIMITED_TRUE,
    )
    # The retracted arm lies behind the shoulder point, over the base (x is the arm direction here).
    segment_length = 0.25
    _arm_geom(
        lift,
        f"{prefix}/carriage",
        geoms,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[segment_length / 2, 0.035, 0.025],
        pos=[-segment_length / 2, 0, 0],
    )
    parent = lift
    segment_joints = []
    for k in range(TELESCOPING_SEGMENTS):
        body = _body(parent, f"{prefix}/arm_l{k}")
        joint = f"{prefix}/arm_l{k}"
        body.add_joint(
            name=joint,
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[1, 0, 0],
            range=[
                arm.extension_range[0] / TELESCOPING_SEGMENTS,
                arm.extension_range[1] / TELESCOPING_SEGMENTS,
            ],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
        half_y, half_z = 0.03 - 0.004 * k, 0.02 - 0.002 * k
        _arm_geom(
            body,
            f"{prefix}/arm_l{k}",
            geoms,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[segment_length / 2, half_y, half_z],
            pos=[-segment_length / 2, 0, 0],
        )
        segment_joints.append(joint)
        parent = body
    gripper = _body(parent, f"{prefix}/gripper_link")
    gripper.add_joint(
        name=f"{prefix}/wrist_yaw",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=[0, 0, 1],
        range=_hinge_range(spec, 0.0, math.pi),
        limited=mujoco.mjtLimited.mjLIMITED_TRUE,
    )
    length = arm.gripper_offset - tip_clearance
    _arm_geom(
        gripper,
        f"{prefix}/gripper",
        geoms,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[length / 2, 0.02, 0.015],
        pos=[length / 2, 0, 0],
    )
    gripper.add_site(name=f"{prefix}/grasp_center", pos=[arm.gripper_offset, 0, 0], size=[0.01, 0, 0])
    _base_geom(
        base,
        f"{prefix}/mast",
        base_geoms,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        rgba=_DARK,
        size=[0.03, 0.03, robot.camera.position[2] / 2],
        pos=[arm.shoulder[0] - 0.06, 0.0, robot.camera.position[2] / 2],
    )
    joints = {"lift": (f"{prefix}/lift",), "extension": tuple(segment_joints)}
    return {**joints, "wrist_yaw": (f"{prefix}/wrist_yaw",)}, geoms


def _add_serial_arm(spec, base, robot, prefix: str, tip_clearance: float):
    serial = robot.arm.serial
    geoms: list[str] = []
    parent = _body(base, f"{prefix}/arm_mount", pos=list(serial.mount_xyz), quat=_yaw_quat(serial.mount_yaw))
    joints = {}
    links = list(serial.joints)
    for i, joint in enumerate(links):
        body = _body(parent, f"{prefix}/{joint.name}_link", pos=list(joint.origin_xyz))
        body.add_joint(
            name=f"{prefix}/{joint.name}",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=list(joint.axis),
            range=_hinge_range(spec, joint.lower, joint.upper),
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
        joints[joint.name] = (f"{prefix}/{joint.name}",)
        end = np.asarray(
            links[i + 1].origin_xyz if i + 1 < len(links) else serial.tool_offset, dtype=np.float64
        )
        if i + 1 == len(links):  # the gripper stops short of the grasp centre, where the object is
            end = end * max(0.0, 1.0 - tip_clearance / max(float(np.linalg.norm(end)), 1e-9))
        if float(np.linalg.norm(end)) > 1e-6:
            radius = 0.025 if i + 1 == len(links) else 0.035
            _arm_geom(
                body,
                f"{prefix}/{joint.name}_geom",
                geoms,
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                size=[radius, 0, 0],
                fromto=[0, 0, 0, *end.tolist()],
            )
        parent = body
    parent.add_site(name=f"{prefix}/grasp_center", pos=list(serial.tool_offset), size=[0.01, 0, 0])
    return joints, geoms


def add_robot(
    spec: mujoco.MjSpec, robot, prefix: str = "robot", tip_clearance: float = 0.04
) -> RobotBodyNames:
    """Add ``robot`` (an ``engine.robots.RobotConfig``) to ``spec``'s world body (module docstring).

    ``tip_clearance`` (m): the gripper geom ends that far before the grasp centre, where the grasped
    object (excluded from collision checks) sits."""
    base = _body(spec.worldbody, f"{prefix}/base_link")
    base_joints = (f"{prefix}/base_x", f"{prefix}/base_y", f"{prefix}/base_yaw")
    base.add_joint(name=base_joints[0], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
    base.add_joint(name=base_joints[1], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0])
    base.add_joint(name=base_joints[2], type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
    base_geoms: list[str] = []
    half_height = max(robot.body_height - BASE_GROUND_CLEARANCE, 1e-3) / 2
    _base_geom(
        base,
        f"{prefix}/footprint",
        base_geoms,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        rgba=_GREY,
        size=[robot.footprint_length / 2, robot.footprint_width / 2, half_height],
        pos=[0, 0, BASE_GROUND_CLEARANCE + half_height],
    )
    R_base_mjcam = opencv_camera_rotation_to_mujoco(robot.T_base_cam()[:3, :3])
    base.add_camera(
        name=f"{prefix}/nav_camera",
        pos=list(robot.camera.position),
        quat=_quat_of_matrix(R_base_mjcam),
        fovy=math.degrees(robot.camera.fovy),
    )
    if robot.arm.kind == "telescoping":
        arm_joints, geoms = _add_telescoping_arm(spec, base, robot, prefix, tip_clearance, base_geoms)
    elif robot.arm.kind == "serial":
        arm_joints, geoms = _add_serial_arm(spec, base, robot, prefix, tip_clearance)
    else:
        raise ValueError(f"robot {robot.name!r}: unknown arm kind {robot.arm.kind!r} (telescoping | serial)")
    return RobotBodyNames(
        prefix,
        base_joints,
        arm_joints,
        tuple(geoms),
        f"{prefix}/nav_camera",
        f"{prefix}/grasp_center",
        tuple(base_geoms),
    )


def robot_spec(robot, prefix: str = "robot") -> tuple[mujoco.MjSpec, RobotBodyNames]:
    """The robot alone on a floor plane: for inspection, rendering and the kinematics tests."""
    spec = mujoco.MjSpec()
    spec.modelname = f"{robot.name}_robot"
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1])
    return spec, add_robot(spec, robot, prefix)


def set_configuration(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    names: RobotBodyNames,
    pose_world,
    joint_names: tuple[str, ...],
    q: tuple[float, ...],
) -> None:
    """Write a base pose ``(x, y, theta)`` (m, rad) and an arm configuration (``IKResult.joint_names``/``q``;
    ``base_yaw`` adds to theta, a telescoping ``extension`` is shared equally by the segments) into
    ``data.qpos``; arm joints not named are 0 (Stretch's wrist: the gripper along the arm, where IK
    puts the grasp centre). The caller runs ``mj_kinematics`` (or ``mj_forward``)."""
    x, y, theta = (float(v) for v in pose_world)
    values = dict(zip(joint_names, (float(v) for v in q)))
    theta += values.pop("base_yaw", 0.0)
    unknown = sorted(set(values) - set(names.arm_joints))
    if unknown:
        raise KeyError(
            f"joint {unknown[0]!r} is not one of this robot's arm joints {sorted(names.arm_joints)}"
        )
    for joint, value in zip(names.base_joints, (x, y, theta)):
        data.qpos[model.jnt_qposadr[model.joint(joint).id]] = value
    for name, parts in names.arm_joints.items():
        value = values.get(name, 0.0)
        for joint in parts:
            data.qpos[model.jnt_qposadr[model.joint(joint).id]] = value / len(parts)

"""Executing the manipulation once the base stands at its goal: a reach check for pick, physics for place.

Pick (HomeRobot OVMM's baseline uses a snap grasp): the grasp point must be on the target object,
the arm must reach it by IK within its joint limits from the goal pose, and the arm's motion from
stow to that IK solution must touch nothing but the target (MuJoCo, every robot body against the
scene: ``data_gen.motion_check``, the very check the labeller keeps its poses by). Place first
checks the same for the release point, ``RELEASE_HEIGHT`` above the point plus the held object's half
height, with the held object (its bounding cylinder) in the gripper (``check_place_reach``). Then the
scripted part: the held object is teleported upright to ``RELEASE_HEIGHT`` above the predicted point,
released and simulated; success when it rests in contact with the goal receptacle's surface
(contact above 0.05 m, penetration under 1 cm) with linear speed < 0.005 m/s and angular speed
< 0.05 rad/s held for 50 control steps at 30 Hz, as OVMM's stability check does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from unilm_nav.data_gen.arm_clearance import RELEASE_HEIGHT, RobotSceneChecker
from unilm_nav.data_gen.grasp_surface import GRASP_SURFACE_TOLERANCE, grasp_on_object

CONTROL_HZ = 30.0
STABLE_CONTROL_STEPS = 50
LINEAR_REST = 0.005  # m/s
ANGULAR_REST = 0.05  # rad/s
MIN_CONTACT_HEIGHT = 0.05  # m
MAX_PENETRATION = 0.01  # m


@dataclass(frozen=True)
class ManipulationResult:
    success: bool
    reason: str = ""
    details: dict | None = None


def _arm(checks, pose_world, point_world, what: str) -> ManipulationResult:
    """IK and the arm's motion from stow (``checks.arm``): a failed result naming its stage, or success
    with the IK solution; ``details["arm_collisions"]`` holds the motion's ``MotionCheck``."""
    arm = checks.arm(pose_world, point_world)
    if arm.motion is None:
        return ManipulationResult(
            False,
            f"IK cannot reach the {what} from the goal pose ({arm.ik.message})",
            {"ik_error_m": arm.ik.error_m, "target_base": arm.target_base.tolist(), "stage": "base_pose"},
        )
    details = {"ik_q": [float(q) for q in arm.ik.q], "arm_collisions": arm.motion.to_dict()}
    if not arm.motion.clear:
        return ManipulationResult(
            False, arm.motion.describe(arm.motion.steps), {**details, "stage": "manipulation"}
        )
    return ManipulationResult(True, "", details)


def check_pick(scene, robot, pose_world, grasp_world, target_name: str, checks=None) -> ManipulationResult:
    """Whether the robot at ``pose_world`` can snap-grasp ``target_name`` at ``grasp_world`` (metres).

    Checked in order, each failure naming the stage it belongs to in ``details["stage"]``: the point
    is on the target (within ``GRASP_SURFACE_TOLERANCE`` of its geoms, ``data_gen.grasp_surface``: affordance), IK reaches it
    (base_pose), and the arm's motion from stow touches nothing but the target (manipulation).
    ``checks``: the leg's ``motion_check.LegChecks`` (built here for ``target_name`` if not given)."""
    target = scene.info.entity(target_name)
    grasp = np.asarray(grasp_world, dtype=np.float64)
    on_object, off = grasp_on_object(scene, target_name, grasp)
    if not on_object:
        return ManipulationResult(
            False,
            f"the grasp point is not on the target ({100 * off:.1f} cm outside {target.name}; "
            f"a snap grasp needs it within {100 * GRASP_SURFACE_TOLERANCE:.0f} cm)",
            {"off_target_m": off, "stage": "affordance"},
        )
    if checks is None:
        from unilm_nav.data_gen.motion_check import LegChecks

        checks = LegChecks(RobotSceneChecker(scene, robot), robot, "pick", (target_name,))
    return _arm(checks, pose_world, grasp, "grasp point")


def check_place_reach(
    scene, robot, pose_world, point_world, held_name: str, checks=None
) -> ManipulationResult:
    """Whether the arm at ``pose_world`` can bring the held object to its release point over
    ``point_world`` (m): IK reaches the release point (base_pose) and the arm's motion from stow, the
    held object in the gripper, touches nothing (manipulation). ``checks``: the leg's
    ``motion_check.LegChecks`` (built here from the held entity's box if not given)."""
    if checks is None:
        from unilm_nav.data_gen.arm_clearance import HeldObject
        from unilm_nav.data_gen.motion_check import LegChecks

        half = scene.info.entity(held_name).half_extents
        held = HeldObject(float(np.hypot(half[0], half[1])), float(half[2]))
        checks = LegChecks(RobotSceneChecker(scene, robot, held), robot, "place", (), held.half_height)
    return _arm(checks, pose_world, point_world, "release point")


def _free_joint_address(model, body_id: int) -> tuple[int, int]:
    import mujoco

    for joint in range(model.njnt):
        if model.jnt_bodyid[joint] == body_id and model.jnt_type[joint] == mujoco.mjtJoint.mjJNT_FREE:
            return int(model.jnt_qposadr[joint]), int(model.jnt_dofadr[joint])
    raise ValueError(f"body {body_id} has no free joint; only movable objects can be placed")


def _supported_by(model, data, body_id: int, receptacle_geoms: set[int]) -> bool:
    for i in range(data.ncon):
        contact = data.contact[i]
        g1, g2 = int(contact.geom1), int(contact.geom2)
        bodies = {int(model.geom_bodyid[g1]), int(model.geom_bodyid[g2])}
        if (
            body_id in bodies
            and ({g1, g2} & receptacle_geoms)
            and contact.pos[2] > MIN_CONTACT_HEIGHT
            and contact.dist > -MAX_PENETRATION
        ):
            return True
    return False


def simulate_place(
    scene,
    object_name: str,
    point_world,
    receptacle_name: str,
    drop_height: float = RELEASE_HEIGHT,
    max_seconds: float = 6.0,
) -> ManipulationResult:
    """Release ``object_name`` upright just above ``point_world`` and check it comes to rest on the receptacle."""
    import mujoco

    info, model = scene.info, scene.model
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = scene.data.qpos, 0.0
    held = info.entity(object_name)
    receptacle = info.entity(receptacle_name)
    qadr, dadr = _free_joint_address(model, held.body_id)
    point = np.asarray(point_world, dtype=np.float64)
    data.qpos[qadr : qadr + 3] = [point[0], point[1], point[2] + held.half_extents[2] + drop_height]
    data.qpos[qadr + 3 : qadr + 7] = [math.cos(held.yaw / 2), 0.0, 0.0, math.sin(held.yaw / 2)]
    mujoco.mj_forward(model, data)
    steps_per_control = max(1, round(1.0 / (CONTROL_HZ * model.opt.timestep)))
    receptacle_geoms = set(receptacle.geom_ids)
    stable = 0
    for _ in range(int(max_seconds * CONTROL_HZ)):
        for _ in range(steps_per_control):
            mujoco.mj_step(model, data)
        linear = float(np.linalg.norm(data.qvel[dadr : dadr + 3]))
        angular = float(np.linalg.norm(data.qvel[dadr + 3 : dadr + 6]))
        at_rest = linear < LINEAR_REST and angular < ANGULAR_REST
        stable = stable + 1 if at_rest and _supported_by(model, data, held.body_id, receptacle_geoms) else 0
        if stable >= STABLE_CONTROL_STEPS:
            return ManipulationResult(True, "", {"rest_position": data.qpos[qadr : qadr + 3].tolist()})
    rest = data.qpos[qadr : qadr + 3].tolist()
    if rest[2] < receptacle.surface.height - 0.02 if receptacle.surface else rest[2] < MIN_CONTACT_HEIGHT:
        reason = "the object fell off the receptacle"
    else:
        reason = "the object did not come to rest on the receptacle's surface"
    return ManipulationResult(False, reason, {"rest_position": rest})

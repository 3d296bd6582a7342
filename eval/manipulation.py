"""Executing the manipulation once the base stands at its goal: a reach check for pick, physics for place.

Pick (HomeRobot OVMM's baseline uses a snap grasp): the grasp point must be on the target object,
the arm must reach it by IK within its joint limits from the goal pose, and the straight sweep from
the arm's shoulder to the point must not pass through anything but the target (a ray cast: our
stand-in for arm–scene collision checking). Place first checks the same reach, and a sweep that may
lift the held object over the clutter before lowering it onto the point (``check_place_reach``). Place: the
held object is released just above the
predicted point and simulated; success when it rests in contact with the goal receptacle's surface
(contact above 0.05 m, penetration under 1 cm) with linear speed < 0.005 m/s and angular speed
< 0.05 rad/s held for 50 control steps at 30 Hz, as OVMM's stability check does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from unilm_nav.data_gen.grasp_surface import GRASP_SURFACE_TOLERANCE, grasp_on_object
from unilm_nav.engine.geometry import world_to_base
from unilm_nav.engine.geometry.frames import base_pose_to_matrix

CONTROL_HZ = 30.0
STABLE_CONTROL_STEPS = 50
LINEAR_REST = 0.005  # m/s
ANGULAR_REST = 0.05  # rad/s
MIN_CONTACT_HEIGHT = 0.05  # m
MAX_PENETRATION = 0.01  # m
RAY_END_SLACK = 0.03  # m: the sweep may meet other geoms this close to the grasp point


@dataclass(frozen=True)
class ManipulationResult:
    success: bool
    reason: str = ""
    details: dict | None = None


def _shoulder_world(robot, pose_world, point_world) -> np.ndarray:
    """The arm's shoulder in the world; a telescoping arm's lift brings it to the point's height."""
    T = base_pose_to_matrix(*pose_world)
    shoulder = np.asarray(robot.arm.shoulder, dtype=np.float64).copy()
    if robot.arm.kind == "telescoping":
        shoulder[2] = float(point_world[2])
    return (T @ np.append(shoulder, 1.0))[:3]


def _ray_hit(scene, start: np.ndarray, end: np.ndarray, exclude_body: int = -1):
    """``(distance to the first geom hit along start -> end or -1, its entity or None, |end - start|)``."""
    import mujoco

    offset = end - start
    distance = float(np.linalg.norm(offset))
    geom = np.array([-1], dtype=np.int32)
    hit = mujoco.mj_ray(
        scene.model, scene.data, start, offset / max(distance, 1e-9), None, 1, exclude_body, geom
    )
    return float(hit), (scene.info.entity_of_geom(int(geom[0])) if geom[0] >= 0 else None), distance


def _reach(robot, pose_world, point: np.ndarray, what: str):
    """IK from the base pose to ``point`` (world); a failed ``ManipulationResult`` or the IK result."""
    from unilm_nav.engine.geometry.ik import solve_position_ik

    in_base = world_to_base(base_pose_to_matrix(*pose_world), point)
    ik = solve_position_ik(robot, in_base)
    if not ik.success:
        return ManipulationResult(
            False,
            f"IK cannot reach the {what} from the goal pose ({ik.message})",
            {"ik_error_m": ik.error_m, "target_base": in_base.tolist(), "stage": "base_pose"},
        )
    return ik


def check_pick(scene, robot, pose_world, grasp_world, target_name: str) -> ManipulationResult:
    """Whether the robot at ``pose_world`` can snap-grasp ``target_name`` at ``grasp_world`` (metres).

    Checked in order, each failure naming the stage it belongs to in ``details["stage"]``: the point
    is on the target (within ``GRASP_SURFACE_TOLERANCE`` of its geoms, ``data_gen.grasp_surface``: affordance), IK reaches it
    (base_pose), and the shoulder-to-point sweep meets nothing but the target on the way
    (manipulation)."""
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
    ik = _reach(robot, pose_world, grasp, "grasp point")
    if isinstance(ik, ManipulationResult):
        return ik
    start = _shoulder_world(robot, pose_world, grasp)
    hit, hit_entity, distance = _ray_hit(scene, start, grasp)
    if 0 <= hit < distance - RAY_END_SLACK and (hit_entity is None or hit_entity.name != target.name):
        name = hit_entity.name if hit_entity is not None else "the scene"
        return ManipulationResult(
            False,
            f"the arm's path to the grasp point is blocked by {name}",
            {"ray_hit_m": hit, "distance_m": distance, "stage": "manipulation"},
        )
    return ManipulationResult(True, "", {"ik_q": [float(q) for q in ik.q]})


def check_place_reach(
    scene,
    robot,
    pose_world,
    point_world,
    held_name: str,
    clearance: float = 0.02,
    max_carry: float = 0.4,
    step: float = 0.02,
):
    """Whether the arm at ``pose_world`` can bring the held object over ``point_world`` (m) and lower
    it there: IK reaches the point, and for some carry height ``H`` from ``clearance`` to
    ``max_carry`` m above it, the sweep from the shoulder to ``H`` above the point and the descent
    from there are free of the scene (the held body excluded): lift over the clutter, extend, lower."""
    point = np.asarray(point_world, dtype=np.float64)
    ik = _reach(robot, pose_world, point, "placement point")
    if isinstance(ik, ManipulationResult):
        return ik
    held = scene.info.entity(held_name).body_id
    low = point + np.array([0.0, 0.0, clearance])
    blocker = None
    for lift in np.arange(clearance, max_carry + 1e-9, step):
        above = point + np.array([0.0, 0.0, lift])
        start = _shoulder_world(robot, pose_world, above)
        hit, entity, distance = _ray_hit(scene, start, above, held)
        if 0 <= hit < distance - 1e-3:
            blocker = blocker or entity
            continue
        down, below, drop = _ray_hit(scene, above, low, held) if lift > clearance else (-1.0, None, 0.0)
        if 0 <= down < drop - 1e-3:
            blocker = blocker or below
            continue
        return ManipulationResult(True, "", {"ik_q": [float(q) for q in ik.q], "carry_height_m": float(lift)})
    name = blocker.name if blocker is not None else "the scene"
    return ManipulationResult(
        False, f"the arm's path to the placement point is blocked by {name}", {"stage": "manipulation"}
    )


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
    drop_height: float = 0.02,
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

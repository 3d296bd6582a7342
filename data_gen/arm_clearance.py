"""Arm–scene collision for candidate base poses: the scene with the robot added, posed by IK, asked to MuJoCo.

The base-pose label keeps a pose only if the arm, at the IK solution for the target, touches nothing
but what it may touch: the target object for pick (its geoms are what the gripper closes on). For
place, the arm is checked where it releases the held object: the grasp centre ``carry_height`` m
above the object's half height over the place point (``place_carry_point``), not on the surface.

One checker per scene: ``scene.spec`` is copied, ``robot_model.add_robot`` adds the robot after
every scene body (so the scene's joints keep their qpos addresses), the copy is compiled once and
given the scene's settled ``qpos``. Each pose is then ``mj_kinematics`` + ``mj_collision``: tens of
microseconds. A contact counts when it penetrates more than ``penetration_tolerance`` m (touching is
not a collision; a gripper skimming a table top by a millimetre is not a failed grasp).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .robot_model import RobotBodyNames, add_robot, set_configuration


@dataclass(frozen=True)
class ArmClearanceConfig:
    penetration_tolerance: float = 0.005  # m
    carry_height: float = 0.02  # m above the held object's half height over a place point
    tip_clearance: float = 0.04  # m between the gripper geom's end and the grasp centre


def place_carry_point(point_world, object_half_height: float, cfg: ArmClearanceConfig = ArmClearanceConfig()):
    """Where the grasp centre is when the held object is released over ``point_world`` (m, world)."""
    p = np.asarray(point_world, dtype=np.float64).reshape(3).copy()
    p[2] += object_half_height + cfg.carry_height
    return p


class ArmSceneChecker:
    """``colliding(poses, joint_names, q, allowed)``: per base pose, the entity the posed arm runs into
    (or None). Built once per scene (module docstring)."""

    def __init__(self, scene, robot, cfg: ArmClearanceConfig = ArmClearanceConfig()):
        import mujoco  # after robot_model, which sets MUJOCO_GL before MuJoCo's first import

        self.cfg, self.robot, self.info = cfg, robot, scene.info
        spec = scene.spec.copy()
        self.names: RobotBodyNames = add_robot(spec, robot, tip_clearance=cfg.tip_clearance)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        if self.model.ngeom < scene.model.ngeom or scene.model.nq > self.model.nq:
            raise RuntimeError("adding the robot changed the scene's geoms or joints")
        self.data.qpos[: scene.model.nq] = scene.data.qpos
        self._arm_geoms = np.array([self.model.geom(name).id for name in self.names.arm_geoms])
        self._is_arm = np.zeros(self.model.ngeom, dtype=bool)
        self._is_arm[self._arm_geoms] = True
        self._scene_ngeom = scene.model.ngeom  # the scene's geom ids are unchanged in the copy
        # Only arm-scene pairs: scene geoms keep contype 1 and lose their affinity, arm geoms the
        # reverse, so MuJoCo skips the many scene-scene contacts (objects resting on furniture).
        colliding = (self.model.geom_contype[: self._scene_ngeom] != 0) | (
            self.model.geom_conaffinity[: self._scene_ngeom] != 0
        )
        self.model.geom_contype[: self._scene_ngeom][colliding] = 1
        self.model.geom_conaffinity[: self._scene_ngeom] = 0
        self.model.geom_contype[self._arm_geoms] = 0
        self.model.geom_conaffinity[self._arm_geoms] = 1

    def colliding(self, poses_world, joint_names, q, allowed: tuple[str, ...] = ()) -> list[str | None]:
        """For each ``(x, y, theta)`` in ``poses_world`` (m, rad): the name of the first scene entity the
        arm penetrates at ``q`` (``IKResult`` joint names and values), skipping ``allowed`` entities;
        None where the arm is clear."""
        import mujoco

        allowed_geoms = set()
        for name in allowed:
            allowed_geoms.update(self.info.entity(name).geom_ids)
        hits: list[str | None] = []
        for pose in np.asarray(poses_world, dtype=np.float64).reshape(-1, 3):
            set_configuration(self.model, self.data, self.names, pose, tuple(joint_names), tuple(q))
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_collision(self.model, self.data)
            hits.append(self._first_hit(allowed_geoms))
        return hits

    def _first_hit(self, allowed_geoms: set[int]) -> str | None:
        for contact in self.data.contact[: self.data.ncon]:
            g1, g2 = int(contact.geom1), int(contact.geom2)
            if self._is_arm[g1] == self._is_arm[g2]:
                continue
            other = g2 if self._is_arm[g1] else g1
            if other >= self._scene_ngeom or other in allowed_geoms:
                continue
            if contact.dist < -self.cfg.penetration_tolerance:
                entity = self.info.entity_of_geom(other)
                return entity.name if entity is not None else self.model.geom(other).name or f"geom {other}"
        return None

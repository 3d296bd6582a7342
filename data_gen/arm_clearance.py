"""Robot–scene collision in MuJoCo: the scene with the robot (and the object it holds) added, posed, asked.

One checker decides for the labeller and the benchmark's scorer alike (``motion_check`` drives it
along the motions): which scene entity a robot body penetrates at a base pose and arm configuration.
The robot bodies are the base (footprint box, Stretch's mast), the arm's links and gripper, and
for place the held object. The numbers are module constants, not settings, so the labels and the
scorer cannot be built with two different thresholds:

- ``PENETRATION_TOLERANCE``: a contact counts when it penetrates more than 5 mm (touching is not a
  collision; a gripper skimming a table top by a millimetre is not a failed grasp);
- ``RELEASE_HEIGHT``: place releases the held object with its bottom 2 cm above the place point
  (``place_carry_point`` is the grasp centre then); ``eval.manipulation.simulate_place`` drops it
  from the same height;
- ``TIP_CLEARANCE``: the gripper geom ends 4 cm before the grasp centre, where the grasped object is.

The held object is its bounding cylinder (the radius and half height the episode records, upright,
centred on the grasp centre), on both sides: the labeller never builds the object's body, and a
bounding cylinder that is clear means the object is. It rides on three slide joints set to the
grasp centre after a first ``mj_kinematics`` (so it stays upright whatever the wrist does, as the
scripted release sets it down upright).

One checker per scene (and held object): ``scene.spec`` is copied, ``robot_model.add_robot`` adds the
robot after every scene body (so the scene's joints keep their qpos addresses), the copy is compiled
once and given the scene's settled ``qpos``. A configuration is then ``mj_kinematics`` (twice with a
held object) + ``mj_collision``: tens of microseconds. Only robot–scene pairs are tested: scene
geoms keep contype 1 and lose their affinity, robot geoms the reverse. MuJoCo (``robot_model``) is
imported when a checker is built, so the constants are free to import.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PENETRATION_TOLERANCE = 0.005  # m
RELEASE_HEIGHT = 0.02  # m between the released object's bottom and the place point
TIP_CLEARANCE = 0.04  # m between the gripper geom's end and the grasp centre
PARTS = ("base", "arm", "held")


@dataclass(frozen=True)
class ArmClearanceConfig:
    """The labeller's switch for the robot–scene checks (``LabelConfig.arm_clearance``; None skips them).
    It holds no numbers on purpose: the checks are the scorer's (module docstring)."""


@dataclass(frozen=True)
class HeldObject:
    """The held object's bounding cylinder (m): ``approach.Target.held_radius`` and ``object_half_height``."""

    radius: float
    half_height: float


@dataclass(frozen=True)
class Contact:
    """One robot–scene contact deeper than ``PENETRATION_TOLERANCE``: the robot ``part`` (base | arm |
    held), the scene ``entity`` (or geom name) and the penetration depth (m, positive)."""

    part: str
    entity: str
    depth_m: float

    def to_dict(self) -> dict:
        return {"part": self.part, "entity": self.entity, "depth_m": round(self.depth_m, 4)}


def place_carry_point(point_world, object_half_height: float):
    """Where the grasp centre is when the held object is released over ``point_world`` (m, world)."""
    p = np.asarray(point_world, dtype=np.float64).reshape(3).copy()
    p[2] += object_half_height + RELEASE_HEIGHT
    return p


class RobotSceneChecker:
    """``contacts(pose, configuration, allowed)``: the robot's contacts with the scene there; built once
    per scene and held object (module docstring)."""

    def __init__(self, scene, robot, held: HeldObject | None = None):
        from .robot_model import ROBOT_GROUP, add_robot, set_configuration  # sets MUJOCO_GL first

        self.robot, self.info, self.held = robot, scene.info, held
        import mujoco

        self._set_configuration = set_configuration
        spec = scene.spec.copy()
        self.names = add_robot(spec, robot, tip_clearance=TIP_CLEARANCE)
        held_geoms = []
        if held is not None:
            body = spec.worldbody.add_body(name=f"{self.names.prefix}/held")
            for axis, name in zip(np.eye(3), "xyz"):
                body.add_joint(
                    name=f"{self.names.prefix}/held_{name}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis
                )
            body.add_geom(
                name=f"{self.names.prefix}/held",
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=[held.radius, held.half_height, 0.0],
                group=ROBOT_GROUP,
                mass=0.1,
            )
            held_geoms.append(f"{self.names.prefix}/held")
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        if self.model.ngeom < scene.model.ngeom or scene.model.nq > self.model.nq:
            raise RuntimeError("adding the robot changed the scene's geoms or joints")
        self.data.qpos[: scene.model.nq] = scene.data.qpos
        self._scene_ngeom = scene.model.ngeom  # the scene's geom ids are unchanged in the copy
        self._part = np.full(self.model.ngeom, -1, dtype=np.int64)  # index into PARTS; -1: scene
        for part, names in enumerate((self.names.base_geoms, self.names.arm_geoms, held_geoms)):
            for name in names:
                self._part[self.model.geom(name).id] = part
        robot_geoms = np.flatnonzero(self._part >= 0)
        self._held_qpos = (
            int(self.model.jnt_qposadr[self.model.joint(f"{self.names.prefix}/held_x").id]) if held else None
        )
        self._site = self.model.site(self.names.grasp_site).id
        colliding = (self.model.geom_contype[: self._scene_ngeom] != 0) | (
            self.model.geom_conaffinity[: self._scene_ngeom] != 0
        )
        self.model.geom_contype[: self._scene_ngeom][colliding] = 1
        self.model.geom_conaffinity[: self._scene_ngeom] = 0
        self.model.geom_contype[robot_geoms] = 0
        self.model.geom_conaffinity[robot_geoms] = 1
        self._allowed: dict[tuple[str, ...], np.ndarray] = {}

    def allowed_geoms(self, allowed: tuple[str, ...]) -> np.ndarray:
        """Bool mask over the model's geoms of the ``allowed`` entities' geoms (cached)."""
        key = tuple(allowed)
        if key not in self._allowed:
            mask = np.zeros(self.model.ngeom, dtype=bool)
            for name in key:
                mask[list(self.info.entity(name).geom_ids)] = True
            self._allowed[key] = mask
        return self._allowed[key]

    def grasp_centre(self) -> np.ndarray:
        """The grasp site (m, world) at the last configuration checked."""
        return self.data.site_xpos[self._site].copy()

    def contacts(
        self, pose_world, configuration: dict[str, float], allowed: tuple[str, ...] = (), parts=PARTS
    ) -> list[Contact]:
        """Every robot–scene contact deeper than ``PENETRATION_TOLERANCE`` with the base at ``pose_world``
        ``(x, y, theta)`` (m, rad) and the arm at ``configuration`` (joint name -> value, as
        ``set_configuration`` takes them), skipping the ``allowed`` entities' geoms and robot parts not in
        ``parts``."""
        import mujoco

        model, data = self.model, self.data
        self._set_configuration(
            model, data, self.names, pose_world, tuple(configuration), tuple(configuration.values())
        )
        mujoco.mj_kinematics(model, data)
        if self._held_qpos is not None:
            data.qpos[self._held_qpos : self._held_qpos + 3] = data.site_xpos[self._site]
            mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        if data.ncon == 0:
            return []
        dist = np.asarray(data.contact.dist[: data.ncon])
        geoms = np.asarray(data.contact.geom[: data.ncon]).reshape(-1, 2)
        deep = np.flatnonzero(dist < -PENETRATION_TOLERANCE)
        mask = self.allowed_geoms(allowed)
        found = []
        for i in deep:
            g1, g2 = int(geoms[i, 0]), int(geoms[i, 1])
            robot, other = (g1, g2) if self._part[g1] >= 0 else (g2, g1)
            if self._part[robot] < 0 or self._part[other] >= 0 or other >= self._scene_ngeom or mask[other]:
                continue
            if PARTS[self._part[robot]] not in parts:
                continue
            entity = self.info.entity_of_geom(other)
            name = entity.name if entity is not None else model.geom(other).name or f"geom {other}"
            found.append(Contact(PARTS[self._part[robot]], name, float(-dist[i])))
        return found

    def colliding(self, poses_world, joint_names, q, allowed: tuple[str, ...] = ()) -> list[str | None]:
        """For each ``(x, y, theta)`` in ``poses_world`` (m, rad): the name of the first scene entity the
        robot penetrates with its arm at ``q`` (``IKResult`` joint names and values), skipping ``allowed``
        entities; None where it is clear."""
        configuration = dict(zip(joint_names, (float(v) for v in q)))
        hits: list[str | None] = []
        for pose in np.asarray(poses_world, dtype=np.float64).reshape(-1, 3):
            found = self.contacts(pose, configuration, allowed)
            hits.append(found[0].entity if found else None)
        return hits

"""Robot configurations: one frozen dataclass per robot, looked up by name.

The same numbers feed the prompt text (:meth:`RobotConfig.describe`), labelling (reach bands,
footprint), IK (``engine.geometry.ik``) and evaluation, so a robot is described exactly once.
Frames: base frame REP-103 (origin on the floor under the base centre, x forward, y left, z up);
cameras OpenCV optical. Metres and radians throughout.

Registry: :func:`get_robot` by name (a typo lists the valid names); :func:`robot_names`. Every
entry is covered by the registry-wide contract test in ``tests/engine/test_robots.py``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from unilm_nav.registry import UnknownNameError, lookup

from .geometry.camera import CameraIntrinsics
from .geometry.frames import optical_rotation, pose_matrix
from .geometry.serial_arm import RevoluteJoint, SerialArm, shoulder_position


def _num(value: float) -> str:
    """A number for prompt text: up to 3 decimals, trailing zeros dropped (0.235, 0.83, 1.1, 0)."""
    text = f"{value:.3f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


class UnknownRobotError(UnknownNameError, ValueError):
    """A robot name that is not in the registry (a ``KeyError`` like every unknown name, and a
    ``ValueError`` as robot errors were before the shared lookup)."""

    def describe(self) -> str:  # the wording robot errors had, which episode and API messages quote
        hint = f" Did you mean {self.suggestion!r}?" if self.suggestion else ""
        return f"unknown robot {self.name!r}; valid names: {', '.join(self.valid)}.{hint}"


@dataclass(frozen=True)
class CameraMount:
    """Where the navigation RGB-D camera sits on the base and what it sees.

    ``position`` (metres, base frame) is the optical centre; ``yaw`` turns the view CCW from the
    base's +x (0 = forward); ``tilt`` raises it, **negative looks down** (HomeRobot's sign).
    ``fovy`` is the vertical full field of view in radians (MuJoCo's meaning), pixels square.
    """

    position: tuple[float, float, float]
    yaw: float
    tilt: float
    width: int
    height: int
    fovy: float

    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics.from_fovy(self.fovy, self.width, self.height)

    def T_base_cam(self) -> np.ndarray:
        """4x4 pose of the OpenCV camera in the base frame."""
        return pose_matrix(optical_rotation(self.yaw, self.tilt), self.position)


class ArmKind:
    """What differs between kinds of arm (``ArmConfig.kind``, ``ARM_KINDS``): how reach is measured
    and what sets the grasp height. Metres, base frame."""

    def grasp_height_range(self, arm: ArmConfig) -> tuple[float, float]:
        """Lowest and highest grasp-centre height above the floor the arm can reach."""
        raise NotImplementedError

    def reach(self, offset: np.ndarray) -> float:
        """The reach distance of ``offset`` (a point minus the shoulder), as ``min_reach``/``max_reach`` bound it."""
        raise NotImplementedError

    def reach_point_height(self, arm: ArmConfig, reach: float, height: float | None) -> tuple[float, float]:
        """``(z, horizontal distance from the shoulder)`` of the point ``reach`` away at ``height``
        (``None``: the kind's default height)."""
        raise NotImplementedError

    def height_clause(self, arm: ArmConfig, lo: float, hi: float) -> str:
        """The end of ``RobotConfig.describe``'s arm sentence: what sets the height."""
        raise NotImplementedError


class TelescopingArmKind(ArmKind):
    """A lift plus a prismatic arm (Stretch): reach is horizontal from the shoulder, the lift sets the
    height (the shoulder's z is the grasp height at lift 0)."""

    def grasp_height_range(self, arm: ArmConfig) -> tuple[float, float]:
        lo, hi = arm.lift_range
        return arm.shoulder[2] + lo, arm.shoulder[2] + hi

    def reach(self, offset: np.ndarray) -> float:
        """The reach distance of ``offset`` (metres, from the shoulder): horizontal."""
        return float(np.hypot(offset[0], offset[1]))

    def reach_point_height(self, arm: ArmConfig, reach: float, height: float | None) -> tuple[float, float]:
        """``(z, horizontal distance)`` of the point ``reach`` from the shoulder at ``height`` (default mid-lift)."""
        return (sum(self.grasp_height_range(arm)) / 2 if height is None else height), reach

    def height_clause(self, arm: ArmConfig, lo: float, hi: float) -> str:
        return f", at a height set by a lift from {_num(lo)} m to {_num(hi)} m above the floor."


class SerialArmKind(ArmKind):
    """Revolute joints (the Z1): reach is the 3D distance from the shoulder, there is no lift."""

    def grasp_height_range(self, arm: ArmConfig) -> tuple[float, float]:
        """The shoulder height +- max reach, floored at 0 (an outer bound; IK decides)."""
        z = arm.shoulder[2]
        return max(0.0, z - arm.max_reach), z + arm.max_reach

    def reach(self, offset: np.ndarray) -> float:
        return float(np.linalg.norm(offset))

    def reach_point_height(self, arm: ArmConfig, reach: float, height: float | None) -> tuple[float, float]:
        z = arm.shoulder[2] if height is None else height
        return z, math.sqrt(max(0.0, reach * reach - (z - arm.shoulder[2]) ** 2))

    def height_clause(self, arm: ArmConfig, lo: float, hi: float) -> str:
        return f", with the shoulder {_num(arm.shoulder[2])} m above the floor and no lift."


# ``ArmConfig.kind`` -> how that kind of arm measures reach and height; the one place the kind is read
# here (engine/geometry/ik.py still switches on it to pick a solver)
ARM_KINDS = {"telescoping": TelescopingArmKind(), "serial": SerialArmKind()}


@dataclass(frozen=True)
class ArmConfig:
    """What the arm can reach, in the base frame.

    ``kind`` is ``"telescoping"`` (a lift plus a prismatic arm, Stretch) or ``"serial"`` (revolute
    joints in ``serial``). ``mount_angle`` (radians) is the manipulation direction in the base
    frame: 0 = forward (+x), ``-pi/2`` = to the robot's right (-y). ``shoulder`` (metres, base
    frame) is the point reach is measured from; for a telescoping arm its z is the grasp height at
    lift 0 and reach is horizontal (height is the lift's job), for a serial arm reach is the 3D
    distance. ``min_reach``/``max_reach`` bound that distance. ``gripper_offset`` is the distance
    (metres) from the arm's last joint or its end to the grasp centre. ``lift_range`` and
    ``extension_range`` (metres) are the prismatic joints' travel, ``None`` where absent.
    """

    kind: str
    mount_angle: float
    shoulder: tuple[float, float, float]
    min_reach: float
    max_reach: float
    gripper_offset: float
    lift_range: tuple[float, float] | None = None
    extension_range: tuple[float, float] | None = None
    serial: SerialArm | None = None
    home_q: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        lookup(self.kind, ARM_KINDS, "arm kind")  # a typo lists the kinds

    @property
    def kinematics(self) -> ArmKind:
        """How this kind of arm measures reach and height (``ARM_KINDS``)."""
        return ARM_KINDS[self.kind]

    @property
    def base_position(self) -> np.ndarray:
        """Where the arm is attached (metres, base frame): the serial arm's mount, else the shoulder."""
        return np.asarray(self.serial.mount_xyz if self.serial else self.shoulder, dtype=np.float64)

    @property
    def direction(self) -> np.ndarray:
        """Unit manipulation direction in the base frame (z = 0)."""
        return np.array([math.cos(self.mount_angle), math.sin(self.mount_angle), 0.0])


@dataclass(frozen=True)
class RobotConfig:
    """One robot: footprint, navigation camera, arm; see the module docstring for frames and units.

    ``footprint_length`` (along base x) and ``footprint_width`` (along y) are a rectangle centred
    on the base origin; ``agent_radius`` is the circle the planner inflates obstacles by;
    ``body_height`` the height of the body's top above the floor.
    """

    name: str
    title: str
    footprint_length: float
    footprint_width: float
    agent_radius: float
    body_height: float
    camera: CameraMount
    arm: ArmConfig

    @property
    def manipulation_direction(self) -> np.ndarray:
        return self.arm.direction

    @property
    def inscribed_radius(self) -> float:
        return 0.5 * min(self.footprint_length, self.footprint_width)

    @property
    def circumscribed_radius(self) -> float:
        return 0.5 * math.hypot(self.footprint_length, self.footprint_width)

    def T_base_cam(self) -> np.ndarray:
        """4x4 OpenCV camera pose in the base frame (navigation camera)."""
        return self.camera.T_base_cam()

    def intrinsics(self) -> CameraIntrinsics:
        return self.camera.intrinsics()

    def grasp_height_range(self) -> tuple[float, float]:
        """Lowest and highest grasp-centre height above the floor (metres) the arm can reach.

        Telescoping: the lift's travel. Serial: the shoulder height +- max reach, floored at 0 (an
        outer bound; IK decides).
        """
        return self.arm.kinematics.grasp_height_range(self.arm)

    def reach_of(self, p_base: np.ndarray) -> float:
        """The reach distance (metres) of a base-frame point, as ``min_reach``/``max_reach`` measure it."""
        d = np.asarray(p_base, dtype=np.float64).reshape(3) - np.asarray(self.arm.shoulder)
        return self.arm.kinematics.reach(d)

    def reach_point(self, fraction: float, height: float | None = None) -> np.ndarray:
        """Base-frame point straight along the manipulation direction at ``fraction`` of max reach.

        ``height`` (metres above the floor) defaults to the shoulder's (telescoping: mid-lift).
        The ideal target position labelling aims for (DESIGN: 70-80 % of max reach).
        """
        s = np.asarray(self.arm.shoulder, dtype=np.float64)
        z, horizontal = self.arm.kinematics.reach_point_height(
            self.arm, fraction * self.arm.max_reach, height
        )
        p = s + horizontal * self.arm.direction
        p[2] = z
        return p

    def describe(self) -> str:
        """A short plain-English paragraph for prompts; numbers in metres and radians."""
        c, a = self.camera, self.arm
        cam_dir = "forward" if abs(c.yaw) < 1e-9 else f"{_num(c.yaw)} rad from forward"
        side = {0.0: "forward, along base +x", -math.pi / 2: "to the robot's right, along base -y"}.get(
            a.mount_angle, f"along {_num(a.mount_angle)} rad in the base frame"
        )
        lo, hi = self.grasp_height_range()
        text = (
            f"{self.title}. Base frame: x forward, y left, z up, origin on the floor under the base "
            f"centre. Footprint {_num(self.footprint_length)} m long (x) by {_num(self.footprint_width)} m "
            f"wide (y); it needs a {_num(self.agent_radius)} m clearance radius to move. Camera "
            f"{_num(c.position[2])} m above the floor at x = {_num(c.position[0])} m, looking {cam_dir}, "
            f"tilted {_num(abs(c.tilt))} rad {'down' if c.tilt < 0 else 'up'}, image {c.width} x {c.height} "
            f"px, horizontal field of view {_num(self.intrinsics().fovx)} rad. The arm extends {side} "
            f"(mount angle {_num(a.mount_angle)} rad) from its shoulder at x = {_num(a.shoulder[0])} m, "
            f"y = {_num(a.shoulder[1])} m; it reaches {_num(a.min_reach)} m to {_num(a.max_reach)} m from "
            "there"
        )
        text += a.kinematics.height_clause(a, lo, hi)
        text += (
            f" Best: stand so the target is {_num(0.7 * a.max_reach)} m to {_num(0.8 * a.max_reach)} m "
            "from the shoulder, straight along the arm's direction."
        )
        return text

    def to_dict(self) -> dict:
        """JSON-ready resolved config (saved beside datasets and reports)."""
        return dataclasses.asdict(self)


_STRETCH_FOVX = math.radians(42.0)
STRETCH = RobotConfig(
    name="stretch",
    title="Hello Robot Stretch as in HomeRobot OVMM, a differential-drive base with a lift and a "
    "telescoping arm",
    footprint_length=0.34,
    footprint_width=0.33,
    agent_radius=0.3,  # OVMM's navmesh agent radius
    body_height=0.25,
    # The head camera pans to the arm side to manipulate; the remembered navigation views look
    # forward, which is the mount we model. 480 x 640 portrait, 42 deg horizontal FOV.
    camera=CameraMount(
        position=(0.0, 0.0, 1.31),
        yaw=0.0,
        tilt=-math.pi / 6,
        width=480,
        height=640,
        fovy=2.0 * math.atan(640 / 480 * math.tan(_STRETCH_FOVX / 2)),  # ~0.946 rad = 54.2 deg
    ),
    # The arm line passes over the base origin (x = 0), so facing a target with heading_to_face
    # from the base origin puts it on the arm line. The retracted arm ends ~0.15 m right of the
    # base centre (HomeRobot's RETRACTED_ARM_APPROX_LENGTH); 0.52 m of telescoping travel plus the
    # 0.235 m standoff to the grasp centre (STRETCH_STANDOFF_DISTANCE) gives 0.235-0.755 m reach.
    # We put the grasp centre at the lift height (offset 0 m); a real Stretch differs by a few cm.
    arm=ArmConfig(
        kind="telescoping",
        mount_angle=-math.pi / 2,
        shoulder=(0.0, -0.15, 0.0),
        min_reach=0.235,
        max_reach=0.52 + 0.235,
        gripper_offset=0.235,
        lift_range=(0.0, 1.1),
        extension_range=(0.0, 0.52),
    ),
)

# Unitree Z1 joints as in MuJoCo Menagerie's unitree_z1/z1.xml (origins in metres, limits in rad).
_Z1_JOINTS = (
    RevoluteJoint("joint1", (0.0, 0.0, 0.0585), (0.0, 0.0, 1.0), -2.61799, 2.61799),
    RevoluteJoint("joint2", (0.0, 0.0, 0.045), (0.0, 1.0, 0.0), 0.0, 2.96706),
    RevoluteJoint("joint3", (-0.35, 0.0, 0.0), (0.0, 1.0, 0.0), -2.87979, 0.0),
    RevoluteJoint("joint4", (0.218, 0.0, 0.057), (0.0, 1.0, 0.0), -1.51844, 1.51844),
    RevoluteJoint("joint5", (0.07, 0.0, 0.0), (0.0, 0.0, 1.0), -1.3439, 1.3439),
    RevoluteJoint("joint6", (0.0492, 0.0, 0.0), (1.0, 0.0, 0.0), -2.79253, 2.79253),
)
# Mounted on the body's top (0.60 m) 0.20 m ahead of the centre; the grasp centre is 0.14 m past
# joint6 (Menagerie's gripper jaw pivots 0.10 m past it, the fingers' middle ~4 cm further).
_Z1 = SerialArm(joints=_Z1_JOINTS, mount_xyz=(0.20, 0.0, 0.60), mount_yaw=0.0, tool_offset=(0.14, 0.0, 0.0))

B2Z1 = RobotConfig(
    name="b2z1",
    title="A Unitree B2 quadruped treated as a planar base at its standing height, carrying a "
    "6-joint Unitree Z1 arm on its back",
    footprint_length=1.10,  # B2 standing: ~1.10 x 0.45 x 0.65 m
    footprint_width=0.45,
    agent_radius=0.6,  # half the body diagonal (0.59 m), rounded up: it can turn in place
    body_height=0.60,
    # A RealSense-D435-like RGB-D on a short bracket at the front of the body, 640 x 480, 69 deg
    # horizontal FOV, tilted 20 deg down so tabletops 0.5-1.5 m ahead are in view.
    camera=CameraMount(
        position=(0.50, 0.0, 0.70),
        yaw=0.0,
        tilt=-math.radians(20.0),
        width=640,
        height=480,
        fovy=2.0 * math.atan(480 / 640 * math.tan(math.radians(69.0) / 2)),  # ~0.953 rad
    ),
    # Max reach 0.83 m: upper arm 0.35 + forearm 0.225 + wrist 0.119 + grasp offset 0.14 with
    # the arm straight (checked against FK in the tests). Min reach 0.25 m is practical (closer,
    # the gripper meets its own upper arm and the body), not a kinematic bound.
    arm=ArmConfig(
        kind="serial",
        mount_angle=0.0,
        shoulder=tuple(float(v) for v in shoulder_position(_Z1)),
        min_reach=0.25,
        max_reach=0.83,
        gripper_offset=0.14,
        serial=_Z1,
        home_q=(0.0, 0.785, -0.261, -0.523, 0.0, 0.0),  # Menagerie's "home" keyframe
    ),
)

_REGISTRY: dict[str, RobotConfig] = {robot.name: robot for robot in (STRETCH, B2Z1)}


def robot_names() -> tuple[str, ...]:
    """Registered robot names, sorted."""
    return tuple(sorted(_REGISTRY))


def get_robot(name: str) -> RobotConfig:
    """The registered robot called ``name``; an unknown name raises ``UnknownRobotError`` listing the valid ones."""
    return lookup(name, _REGISTRY, "robot", error=UnknownRobotError)

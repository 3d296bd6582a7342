"""Robot configurations: one frozen dataclass per robot, looked up by name.

The same numbers feed the prompt text (:meth:`RobotConfig.describe`), labelling (reach bands,
footprint), IK (``engine.geometry.ik``) and evaluation, so a robot is described exactly once.
Frames: base frame REP-103 (origin on the floor under the base centre, x forward, y left, z up);
cameras OpenCV optical. Metres and radians throughout.

Registry: :func:`get_robot` by name (a typo lists the valid names) or by the path of a robot file
(``engine.robot_file``: a user's robot, no code); :func:`robot_names`. The registered robots are
such files too (``robot_files/stretch.toml``, ``robot_files/b2z1.toml``). Every entry is covered by
the registry-wide contract test in ``tests/engine/test_robots.py``.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from unilm_nav.registry import UnknownNameError, lookup

from .geometry.camera import CameraIntrinsics
from .geometry.frames import optical_rotation, pose_matrix
from .geometry.serial_arm import SerialArm
from .robot_file import load_robot_file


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

    def with_camera_of_view(
        self,
        intrinsics: CameraIntrinsics,
        T_base_cam: np.ndarray,
        *,
        position_tol_m: float = 0.005,
        angle_tol_rad: float = 0.005,
    ) -> RobotConfig:
        """This robot with the camera a view was actually taken with, for the prompt's description.

        From the view's ``intrinsics`` (image size, vertical field of view) and ``T_base_cam`` (4x4
        OpenCV camera in the base frame: position, yaw and tilt of the optical axis). Each quantity
        within ``position_tol_m`` (metres) or ``angle_tol_rad`` (radians) of the mount keeps the
        mount's value, so calibration noise leaves the text as it was; the image size is exact.
        """
        c, T = self.camera, np.asarray(T_base_cam, dtype=np.float64)
        axis = T[:3, 2]  # the optical axis (camera +z) in the base frame
        yaw = math.atan2(axis[1], axis[0]) if math.hypot(axis[0], axis[1]) > 1e-9 else c.yaw
        tilt = math.atan2(axis[2], math.hypot(axis[0], axis[1]))
        fovy = 2.0 * math.atan(intrinsics.height / (2.0 * intrinsics.fy))
        position = tuple(
            mount if abs(seen - mount) <= position_tol_m else float(seen)
            for seen, mount in zip(T[:3, 3], c.position)
        )

        def near(seen: float, mount: float) -> float:
            return mount if abs(seen - mount) <= angle_tol_rad else seen

        # a size change alone keeps the field of view; the focal length then follows the new size
        same_fov = abs(fovy - c.fovy) <= angle_tol_rad
        camera = CameraMount(
            position=position,
            yaw=near(yaw, c.yaw),
            tilt=near(tilt, c.tilt),
            width=int(intrinsics.width),
            height=int(intrinsics.height),
            fovy=c.fovy if same_fov else fovy,
        )
        return self if camera == c else dataclasses.replace(self, camera=camera)

    def to_dict(self) -> dict:
        """JSON-ready resolved config (saved beside datasets and reports)."""
        return dataclasses.asdict(self)


# The shipped robots are files (robot_files/<name>.toml), read on first use: the same loader and
# validation as a user's robot, so they are tested for free by every test that uses them.
ROBOT_FILES = Path(__file__).parent / "robot_files"
_REGISTRY: dict[str, str] = {"b2z1": "b2z1.toml", "stretch": "stretch.toml"}
_LOADED: dict[tuple, RobotConfig] = {}


def robot_names() -> tuple[str, ...]:
    """Registered robot names, sorted."""
    return tuple(sorted(_REGISTRY))


def is_robot_file(name_or_path: object) -> bool:
    """Whether ``name_or_path`` names a robot file (a ``.toml`` path) rather than a registered robot."""
    return isinstance(name_or_path, (str, os.PathLike)) and str(name_or_path).lower().endswith(".toml")


def get_robot(name_or_path: str | os.PathLike) -> RobotConfig:
    """The registered robot called ``name_or_path``, or the robot a ``.toml`` file at that path describes.

    An unknown name raises ``UnknownRobotError`` listing the valid ones; a bad file ``RobotFileError``
    naming the file and the field. A file is read again only when it changes (size or mtime).
    """
    if is_robot_file(name_or_path):
        path = Path(name_or_path).expanduser()
    else:
        path = ROBOT_FILES / lookup(name_or_path, _REGISTRY, "robot", error=UnknownRobotError)
    try:
        stat = path.stat()
        key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size)
    except OSError:
        key = None  # load_robot_file names the problem
    if key is None or key not in _LOADED:
        robot = load_robot_file(path)
        if key is None:
            return robot
        _LOADED[key] = robot
    return _LOADED[key]

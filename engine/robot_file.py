"""A robot described in a small TOML file: the one loader and the one validation.

``load_robot_file(path)`` returns the same frozen ``RobotConfig`` the rest of the package uses
(prompts, lifting, heading, IK, pose checks, ``data_gen``, ``eval``), so a file robot and a shipped
one (``robot_files/stretch.toml``, ``robot_files/b2z1.toml``) are read by the same code. The format,
with a complete example, is in ``docs/own_robot.md`` ("Your robot in a file"). Lengths are metres
(keys end in ``_m``), angles degrees (``_deg``) except joint values (``_rad``), images pixels (``_px``).

Every problem is a :class:`RobotFileError` naming the file, the field and the value, with the unit
and the range that would be right; an unknown key is refused with the nearest known one. A serial
arm's URDF is read by Pinocchio and must lie inside the robot file's folder (nothing else is read).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10 has no tomllib; tomli is the same parser (pyproject's conditional dependency)
    import tomli as tomllib

from unilm_nav.errors import UserError
from unilm_nav.registry import nearest

FORMAT_VERSION = 1
MAX_FILE_BYTES = 64 * 1024  # a robot file is a few dozen lines
MAX_URDF_BYTES = 4 * 1024 * 1024
MAX_IMAGE_SIDE_PX = 8192
MAX_LENGTH_M = 100.0


class RobotFileError(UserError, ValueError):
    """A robot file is malformed; ``path`` and ``field`` say where (``arm.max_reach_m``)."""

    def __init__(self, path: str | Path, field: str, problem: str):
        self.path, self.field, self.problem = str(path), field, problem
        super().__init__(f"{self.path}: {field}: {problem}")


class _Table:
    """One TOML table being read: every key taken is remembered, the rest are refused by :meth:`done`."""

    def __init__(self, path: Path, prefix: str, doc: Any):
        self.path, self.prefix = path, prefix
        if not isinstance(doc, dict):
            raise self.error("", f"must be a table, got {_kind(doc)} {_short(doc)}")
        self.doc, self.taken = doc, set()

    def error(self, key: str, problem: str) -> RobotFileError:
        field = ".".join(p for p in (self.prefix, key) if p) or "file"
        return RobotFileError(self.path, field, problem)

    def has(self, key: str) -> bool:
        return key in self.doc

    def raw(self, key: str, required: bool = True) -> Any:
        self.taken.add(key)
        if key not in self.doc:
            if required:
                raise self.error(key, "missing")
            return None
        return self.doc[key]

    def string(self, key: str, choices: tuple[str, ...] = (), required: bool = True) -> str | None:
        value = self.raw(key, required)
        if value is None:
            return None
        if not isinstance(value, str) or not value.strip():
            raise self.error(key, f"must be a non-empty string, got {_kind(value)} {_short(value)}")
        if choices and value not in choices:
            hint = nearest(value, choices)
            raise self.error(
                key,
                f"{value!r} is not one of {', '.join(choices)}"
                + (f"; did you mean {hint!r}?" if hint else ""),
            )
        return value

    def number(self, key: str, unit: str, lo: float, hi: float, *, open_lo: bool = False) -> float:
        return _number(self, key, self.raw(key), unit, lo, hi, open_lo)

    def integer(self, key: str, unit: str, lo: int, hi: int) -> int:
        value = self.raw(key)
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise self.error(key, f"must be a whole number of {unit} from {lo} to {hi}, got {_short(value)}")
        return value

    def vector(self, key: str, n: int, unit: str, lo: float, hi: float, required: bool = True):
        value = self.raw(key, required)
        if value is None:
            return None
        if not isinstance(value, list) or len(value) != n:
            raise self.error(key, f"must be a list of {n} numbers ({unit}), got {_short(value)}")
        return tuple(_number(self, f"{key}[{i}]", v, unit, lo, hi, False) for i, v in enumerate(value))

    def interval(self, key: str, unit: str, lo: float, hi: float, required: bool = True):
        pair = self.vector(key, 2, unit, lo, hi, required)
        if pair is not None and not pair[0] < pair[1]:
            raise self.error(key, f"must be [lower, upper] with lower < upper ({unit}), got {list(pair)}")
        return pair

    def table(self, key: str) -> _Table:
        return _Table(self.path, f"{self.prefix}.{key}" if self.prefix else key, self.raw(key))

    def done(self, allowed: tuple[str, ...] = ()) -> None:
        """Refuse any key not taken (or in ``allowed``), with the nearest known key."""
        known = sorted(self.taken | set(allowed))
        for key in self.doc:
            if key not in known:
                hint = nearest(key, known)
                suggestion = f"did you mean {hint!r}? " if hint else ""
                raise self.error(key, f"unknown key; {suggestion}Known keys here: {', '.join(known)}")


def _kind(value: Any) -> str:
    return type(value).__name__


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _number(table: _Table, key: str, value: Any, unit: str, lo: float, hi: float, open_lo: bool) -> float:
    bound = f"{'over' if open_lo else 'from'} {lo:g} {'up ' if open_lo else ''}to {hi:g}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise table.error(key, f"must be a number in {unit} ({bound}), got {_kind(value)} {_short(value)}")
    value = float(value)
    if not math.isfinite(value) or value > hi or value < lo or (open_lo and value == lo):
        raise table.error(key, f"must be {bound} {unit}, got {value:g}")
    return value


def _read_toml(path: Path) -> dict:
    if not path.is_file():
        raise RobotFileError(path, "file", "does not exist or is not a file")
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise RobotFileError(
            path, "file", f"{size:,} bytes, over the limit of {MAX_FILE_BYTES:,} for a robot file"
        )
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise RobotFileError(path, "file", f"is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise RobotFileError(path, "file", f"is not valid TOML: {exc}") from None


def load_robot_file(path: str | Path):
    """The ``RobotConfig`` a robot TOML file describes (module docstring); ``RobotFileError`` on any problem."""
    from .robots import ArmConfig, CameraMount, RobotConfig

    path = Path(path).expanduser()
    doc = _Table(path, "", _read_toml(path))
    version = doc.raw("format_version")
    if version != FORMAT_VERSION:
        raise doc.error("format_version", f"{_short(version)} is not supported; expected {FORMAT_VERSION}")
    name, title = doc.string("name"), doc.string("title")
    if len(name) > 64 or not all(c.isalnum() or c in "-_." for c in name):
        raise doc.error("name", f"must be up to 64 letters, digits, '-', '_' or '.', got {name!r}")
    base = doc.table("base")
    footprint = (
        base.number("footprint_length_m", "m", 0.0, MAX_LENGTH_M, open_lo=True),
        base.number("footprint_width_m", "m", 0.0, MAX_LENGTH_M, open_lo=True),
        base.number("agent_radius_m", "m", 0.0, MAX_LENGTH_M, open_lo=True),
        base.number("body_height_m", "m", 0.0, MAX_LENGTH_M),
    )
    base.done()
    camera = _camera(doc.table("camera"), CameraMount)
    arm = _arm(doc.table("arm"), path, ArmConfig)
    doc.done()
    return RobotConfig(name, title, *footprint, camera=camera, arm=arm)


def _camera(cam: _Table, CameraMount):
    position = (
        cam.number("x_m", "m", -MAX_LENGTH_M, MAX_LENGTH_M),
        cam.number("y_m", "m", -MAX_LENGTH_M, MAX_LENGTH_M),
        cam.number("height_m", "m above the floor", 0.0, MAX_LENGTH_M, open_lo=True),
    )
    yaw = math.radians(cam.number("yaw_deg", "degrees", -180.0, 180.0))
    tilt = math.radians(cam.number("pitch_deg", "degrees (negative looks down)", -90.0, 90.0))
    width = cam.integer("width_px", "pixels", 8, MAX_IMAGE_SIDE_PX)
    height = cam.integer("height_px", "pixels", 8, MAX_IMAGE_SIDE_PX)
    given = [k for k in ("horizontal_fov_deg", "vertical_fov_deg", "intrinsics") if cam.has(k)]
    if len(given) != 1:
        raise cam.error(
            "horizontal_fov_deg",
            "give exactly one of horizontal_fov_deg, vertical_fov_deg or an [camera.intrinsics] table "
            f"(fx_px, fy_px); got {', '.join(given) or 'none'}",
        )
    if given[0] == "horizontal_fov_deg":
        fovx = math.radians(cam.number("horizontal_fov_deg", "degrees", 0.0, 180.0, open_lo=True))
        fovy = 2.0 * math.atan(height / width * math.tan(fovx / 2))
    elif given[0] == "vertical_fov_deg":
        fovy = math.radians(cam.number("vertical_fov_deg", "degrees", 0.0, 180.0, open_lo=True))
    else:
        k = cam.table("intrinsics")
        fx = k.number("fx_px", "pixels", 0.0, 1e6, open_lo=True)
        fy = k.number("fy_px", "pixels", 0.0, 1e6, open_lo=True)
        k.done()
        if abs(fx - fy) > 1e-3 * fy:
            raise k.error(
                "fx_px", f"fx {fx:g} px and fy {fy:g} px differ: the camera mount models square pixels"
            )
        fovy = 2.0 * math.atan(height / (2.0 * fy))
    if fovy >= math.pi - 1e-6 or 2.0 * math.atan(width / height * math.tan(fovy / 2)) >= math.pi - 1e-6:
        raise cam.error(
            given[0], "the field of view reaches 180 degrees across the image; a pinhole camera cannot"
        )
    cam.done()
    return CameraMount(position=position, yaw=yaw, tilt=tilt, width=width, height=height, fovy=fovy)


_ARM_COMMON = ("kind", "manipulation_direction_deg", "min_reach_m", "max_reach_m", "gripper_offset_m")
_TELESCOPING_KEYS = ("shoulder_m", "lift_range_m", "extension_range_m")
_SERIAL_KEYS = (
    "urdf",
    "mount_m",
    "mount_yaw_deg",
    "tool_offset_m",
    "home_q_rad",
    "shoulder_joint",
    "shoulder_m",
    "joint_limits_rad",
)


def _arm(arm: _Table, path: Path, ArmConfig):
    from .robots import ARM_KINDS

    kind = arm.string("kind", tuple(ARM_KINDS))
    direction = math.radians(
        arm.number("manipulation_direction_deg", "degrees (0 forward, -90 right)", -180, 180)
    )
    min_reach = arm.number("min_reach_m", "m", 0.0, MAX_LENGTH_M)
    max_reach = arm.number("max_reach_m", "m", 0.0, MAX_LENGTH_M, open_lo=True)
    if not min_reach < max_reach:
        raise arm.error("max_reach_m", f"must exceed min_reach_m ({min_reach:g} m), got {max_reach:g} m")
    gripper = arm.number("gripper_offset_m", "m", 0.0, MAX_LENGTH_M)
    common = dict(
        kind=kind, mount_angle=direction, min_reach=min_reach, max_reach=max_reach, gripper_offset=gripper
    )
    if kind == "telescoping":
        shoulder = arm.vector("shoulder_m", 3, "m, base frame", -MAX_LENGTH_M, MAX_LENGTH_M)
        lift = arm.interval("lift_range_m", "m of lift travel", 0.0, MAX_LENGTH_M)
        extension = arm.interval("extension_range_m", "m of telescoping travel", 0.0, MAX_LENGTH_M)
        arm.done(_SERIAL_KEYS)
        _refuse_other_kind(arm, _SERIAL_KEYS, kind)
        return ArmConfig(**common, shoulder=shoulder, lift_range=lift, extension_range=extension)
    from .geometry.serial_arm import SerialArm, shoulder_position

    joints = _joint_limit_overrides(arm, _urdf_joints(arm, path))
    mount = arm.vector("mount_m", 3, "m, base frame", -MAX_LENGTH_M, MAX_LENGTH_M)
    mount_yaw = math.radians(arm.number("mount_yaw_deg", "degrees", -180.0, 180.0))
    tool = arm.vector("tool_offset_m", 3, "m, in the last link's frame", -MAX_LENGTH_M, MAX_LENGTH_M)
    serial = SerialArm(joints=joints, mount_xyz=mount, mount_yaw=mount_yaw, tool_offset=tool)
    home = arm.vector(
        "home_q_rad", len(joints), "rad, one per URDF joint", -4 * math.pi, 4 * math.pi, required=False
    )
    for j, q in zip(joints, home or ()):
        if not j.lower <= q <= j.upper:
            raise arm.error(
                "home_q_rad", f"{j.name} = {q:g} rad is outside its limits [{j.lower:g}, {j.upper:g}] rad"
            )
    names = [j.name for j in joints]
    shoulder_joint = (
        arm.string("shoulder_joint", tuple(names), required=False) or names[min(1, len(names) - 1)]
    )
    shoulder = arm.vector("shoulder_m", 3, "m, base frame", -MAX_LENGTH_M, MAX_LENGTH_M, required=False)
    if shoulder is None:
        shoulder = tuple(float(v) for v in shoulder_position(serial, names.index(shoulder_joint)))
    arm.done(_TELESCOPING_KEYS)
    _refuse_other_kind(arm, ("lift_range_m", "extension_range_m"), kind)
    return ArmConfig(**common, shoulder=shoulder, serial=serial, home_q=tuple(home or ()))


def _joint_limit_overrides(arm: _Table, joints: tuple) -> tuple:
    """The URDF's joints with ``[arm.joint_limits_rad]`` applied: ``joint = [lower, upper]`` (radians)
    narrows that joint's range, e.g. to a software range that keeps a cable or the body clear. Each
    override must lie within the URDF's own limits (the hardware's); joints not named keep theirs.
    IK, the MuJoCo robot model of ``data_gen`` and the stow pose all read the narrowed limits."""
    import dataclasses

    if not arm.has("joint_limits_rad"):
        return joints
    table = arm.table("joint_limits_rad")
    names = [j.name for j in joints]
    for key in table.doc:
        if key not in names:
            hint = nearest(key, names)
            raise table.error(
                key,
                f"is not a joint of the arm's URDF; {f'did you mean {hint!r}? ' if hint else ''}"
                f"its joints: {', '.join(names)}",
            )
    narrowed = []
    for joint in joints:
        if joint.name in table.doc:
            lower, upper = table.interval(joint.name, "rad", -4 * math.pi, 4 * math.pi)
            if lower < joint.lower or upper > joint.upper:
                raise table.error(
                    joint.name,
                    f"[{lower:g}, {upper:g}] rad reaches outside the URDF's limits "
                    f"[{joint.lower:g}, {joint.upper:g}] rad; an override may only narrow them",
                )
            joint = dataclasses.replace(joint, lower=lower, upper=upper)
        narrowed.append(joint)
    table.done()
    return tuple(narrowed)


def _refuse_other_kind(arm: _Table, keys: tuple[str, ...], kind: str) -> None:
    for key in keys:
        if key in arm.doc and key not in arm.taken:
            raise arm.error(key, f"is not a key of a {kind} arm (kind = {kind!r})")


def _urdf_joints(arm: _Table, path: Path):
    """The revolute chain of the URDF named by ``arm.urdf``, read by Pinocchio; its root link is the mount."""
    from .geometry.serial_arm import RevoluteJoint

    relative = arm.string("urdf")
    folder = path.resolve().parent
    urdf = (folder / relative).resolve()
    if Path(relative).is_absolute() or not urdf.is_relative_to(folder):
        raise arm.error("urdf", f"{relative!r} must be a path inside the robot file's folder {folder}")
    if not urdf.is_file():
        raise arm.error("urdf", f"{relative!r} ({urdf}) does not exist or is not a file")
    if urdf.stat().st_size > MAX_URDF_BYTES:
        raise arm.error("urdf", f"{relative!r} is over the limit of {MAX_URDF_BYTES:,} bytes")
    import numpy as np
    import pinocchio as pin

    try:
        model = pin.buildModelFromXML(urdf.read_text(encoding="utf-8"))
    except (ValueError, RuntimeError, UnicodeDecodeError) as exc:
        raise arm.error("urdf", f"{relative!r} is not a URDF Pinocchio can read: {exc}") from None
    joints = []
    for i in range(1, model.njoints):
        jm, name, placement = model.joints[i], model.names[i], model.jointPlacements[i]
        kind = jm.shortname()
        where = f"{relative!r}: joint {name!r}"
        if model.parents[i] != i - 1:
            raise arm.error("urdf", f"{where} branches off the chain: a serial arm is one chain of joints")
        axes = {
            "JointModelRX": (1.0, 0.0, 0.0),
            "JointModelRY": (0.0, 1.0, 0.0),
            "JointModelRZ": (0.0, 0.0, 1.0),
        }
        if kind in axes:
            axis = axes[kind]
        elif kind == "JointModelRevoluteUnaligned":
            axis = tuple(float(v) for v in jm.extract().axis)
        else:
            raise arm.error("urdf", f"{where} is {kind}; only revolute joints with limits are supported")
        if not np.allclose(placement.rotation, np.eye(3), atol=1e-9):
            raise arm.error(
                "urdf",
                f"{where} has a rotated origin (rpy); the serial-arm model needs parallel link frames at zero angles",
            )
        lower, upper = float(model.lowerPositionLimit[jm.idx_q]), float(model.upperPositionLimit[jm.idx_q])
        if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
            raise arm.error("urdf", f"{where} needs limits lower < upper in rad, got [{lower:g}, {upper:g}]")
        origin = tuple(float(v) for v in placement.translation)
        joints.append(RevoluteJoint(name, origin, axis, lower, upper))
    if not joints:
        raise arm.error("urdf", f"{relative!r} has no revolute joint")
    return tuple(joints)


EPISODE_ROBOT_FOLDER = "robot"  # where save_episode copies a file robot inside an episode folder


def _urdf_of(path: Path) -> str | None:
    """The ``arm.urdf`` a robot file names (already validated by :func:`load_robot_file`), or ``None``."""
    arm = _read_toml(path).get("arm", {})
    return arm.get("urdf") if isinstance(arm, dict) and arm.get("kind") == "serial" else None


def robot_file_parts(path: str | Path) -> tuple[str, ...]:
    """The files a (valid) robot file consists of, relative to its folder: its own name, then its serial
    arm's URDF if it has one. What a folder that keeps a copy of the robot must copy."""
    path = Path(path)
    urdf = _urdf_of(path)
    return (path.name,) if urdf is None else (path.name, Path(urdf).as_posix())


def robot_file_in_episode(reference: str, folder: str | Path) -> str:
    """The robot file an ``episode.json``'s ``robot`` field names, as a path: ``reference`` is relative to
    the episode ``folder`` and must resolve inside it (``RobotFileError`` otherwise)."""
    root = Path(folder).resolve()
    target = (root / reference).resolve()
    if Path(reference).is_absolute() or not target.is_relative_to(root):
        raise RobotFileError(
            Path(folder) / "episode.json",
            "robot",
            f"{reference!r} must be a robot file inside the episode folder {root} (a path relative to it)",
        )
    return str(target)


def copy_robot_file_into(path: str | Path, folder: str | Path) -> str:
    """Copy the robot file at ``path`` (and its URDF) into ``folder``/``robot/``, unless it already lies
    inside ``folder``; return its path relative to ``folder``, which is what ``episode.json`` records."""
    import shutil

    source, root = Path(path).expanduser().resolve(), Path(folder).resolve()
    if source.is_relative_to(root):
        return source.relative_to(root).as_posix()
    load_robot_file(source)  # the copy must be a valid robot, and its URDF inside its folder
    target = root / EPISODE_ROBOT_FOLDER / source.name
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, target)
    urdf = _urdf_of(source)
    if urdf is not None:
        (target.parent / urdf).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source.parent / urdf, target.parent / urdf)
    return target.relative_to(root).as_posix()


__all__ = [
    "FORMAT_VERSION",
    "RobotFileError",
    "copy_robot_file_into",
    "load_robot_file",
    "robot_file_in_episode",
    "robot_file_parts",
]

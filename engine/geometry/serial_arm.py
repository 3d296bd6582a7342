"""A serial arm described as data, its URDF (generated in code, no files) and its forward kinematics.

Robots with a multi-joint arm (``engine.robots``) list their revolute joints here; IK
(``engine.geometry.ik``) builds a Pinocchio model from :func:`serial_arm_urdf`. The URDF's root
link is the robot **base frame** (REP-103, metres), so IK targets are base-frame points and no
caller has to know where the arm is mounted. Links carry a token inertia: the model is for
kinematics only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .frames import pose_matrix, rotation_z

BASE_LINK = "base"
TOOL_FRAME = "grasp_center"


@dataclass(frozen=True)
class RevoluteJoint:
    """One revolute joint: its origin in the parent link's frame and its axis in its own frame.

    ``origin_xyz`` in metres (no rotation: the arms we model have parallel link frames at zero, as
    MuJoCo Menagerie's ``unitree_z1`` does), ``axis`` a unit vector, limits in radians.
    """

    name: str
    origin_xyz: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float
    upper: float

    def __post_init__(self) -> None:
        if not self.lower < self.upper:
            raise ValueError(
                f"joint {self.name}: lower limit {self.lower} rad must be < upper {self.upper} rad"
            )
        if abs(float(np.linalg.norm(self.axis)) - 1.0) > 1e-9:
            raise ValueError(f"joint {self.name}: axis {self.axis} must be a unit vector")


@dataclass(frozen=True)
class SerialArm:
    """A chain of revolute joints mounted on the base, ending in a grasp-centre point.

    ``mount_xyz`` (metres, base frame) and ``mount_yaw`` (radians about base +z) place the chain's
    root link; ``tool_offset`` is the grasp centre's position (metres) in the last link's frame.
    """

    joints: tuple[RevoluteJoint, ...]
    mount_xyz: tuple[float, float, float]
    mount_yaw: float
    tool_offset: tuple[float, float, float]

    @property
    def lower(self) -> np.ndarray:
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> np.ndarray:
        return np.array([j.upper for j in self.joints])

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)


def _vec(values: tuple[float, ...]) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def serial_arm_urdf(arm: SerialArm, robot_name: str = "arm") -> str:
    """URDF text of ``arm`` rooted at the base frame, with a fixed ``grasp_center`` link at the tool point."""
    inertial = (
        '<inertial><mass value="0.1"/><origin xyz="0 0 0"/>'
        '<inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>'
    )
    parts = [f'<?xml version="1.0"?>\n<robot name="{robot_name}">']
    parts.append(f'<link name="{BASE_LINK}">{inertial}</link>')
    parts.append('<link name="arm_mount">' + inertial + "</link>")
    parts.append(
        f'<joint name="mount" type="fixed"><parent link="{BASE_LINK}"/><child link="arm_mount"/>'
        f'<origin xyz="{_vec(arm.mount_xyz)}" rpy="0 0 {arm.mount_yaw:.12g}"/></joint>'
    )
    parent = "arm_mount"
    for joint in arm.joints:
        child = f"{joint.name}_link"
        parts.append(f'<link name="{child}">{inertial}</link>')
        parts.append(
            f'<joint name="{joint.name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{_vec(joint.origin_xyz)}" rpy="0 0 0"/><axis xyz="{_vec(joint.axis)}"/>'
            f'<limit lower="{joint.lower:.9g}" upper="{joint.upper:.9g}" effort="30" velocity="3"/></joint>'
        )
        parent = child
    parts.append(f'<link name="{TOOL_FRAME}">{inertial}</link>')
    parts.append(
        f'<joint name="tool" type="fixed"><parent link="{parent}"/><child link="{TOOL_FRAME}"/>'
        f'<origin xyz="{_vec(arm.tool_offset)}" rpy="0 0 0"/></joint>'
    )
    parts.append("</robot>\n")
    return "\n".join(parts)


def _axis_rotation(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    """Rodrigues rotation about a unit axis (radians)."""
    k = np.asarray(axis, dtype=np.float64)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def forward_kinematics(arm: SerialArm, q: np.ndarray) -> np.ndarray:
    """Grasp-centre position (metres, base frame) at joint angles ``q`` (radians), in plain numpy.

    Independent of Pinocchio, so tests can check the generated URDF against it.
    """
    q = np.asarray(q, dtype=np.float64).reshape(len(arm.joints))
    T = pose_matrix(rotation_z(arm.mount_yaw), arm.mount_xyz)
    for joint, angle in zip(arm.joints, q):
        T = (
            T
            @ pose_matrix(np.eye(3), joint.origin_xyz)
            @ pose_matrix(_axis_rotation(joint.axis, angle), np.zeros(3))
        )
    return (T @ np.append(np.asarray(arm.tool_offset, dtype=np.float64), 1.0))[:3]


def shoulder_position(arm: SerialArm, joint_index: int = 1) -> np.ndarray:
    """Base-frame position (metres) of joint ``joint_index``'s origin at zero angles (the reach centre).

    For a yaw-pitch-pitch arm such as the Z1 the second joint (index 1, the first pitch axis) is
    the shoulder; its position does not depend on the first joint's yaw.
    """
    T = pose_matrix(rotation_z(arm.mount_yaw), arm.mount_xyz)
    for joint in arm.joints[: joint_index + 1]:
        T = T @ pose_matrix(np.eye(3), joint.origin_xyz)
    return T[:3, 3].copy()

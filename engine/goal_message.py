"""The goal as a navigation stack takes it: ROS 2 ``geometry_msgs/msg/PoseStamped``, plus the arm's settings.

Why its own module: nav2 (``NavigateToPose``'s ``pose``, the ``/goal_pose`` topic) wants a stamped
pose, a frame name and a quaternion, not our ``(x, y, theta)``; writing that conversion by hand on
every robot is where a yaw gets sent as a quaternion's z. One function builds it, one layout is
written (``result.json``'s ``nav_goal``, the API, ``unilm-nav run --print ros``), and the tests check
that layout against the message definition ``rosbags`` carries.

Frames (DESIGN "Goal pose for a navigation stack"): the pose is in the episode's world frame
(``frame_id``, default ``map``), REP-103 (x forward, y left, z up), metres; position
``(x, y, 0)``: the base stands on the floor; orientation the yaw ``theta`` (radians, CCW from the
world's x) as ``(0, 0, sin(theta/2), cos(theta/2))``. The stamp is that of the newest observation
when the episode has stamps, else ``sec = nanosec = 0``, which tf2 reads as "the latest transform".

No ROS import: the dict is plain data, so this runs where rclpy does not install.
"""

from __future__ import annotations

import json
import math
import numbers
from dataclasses import dataclass

DEFAULT_WORLD_FRAME = "map"
_NANO = 1_000_000_000
_INT32 = 2**31


@dataclass(frozen=True)
class Stamp:
    """A ROS 2 ``builtin_interfaces/msg/Time``: whole seconds and nanoseconds in ``[0, 1e9)``."""

    sec: int = 0
    nanosec: int = 0

    def __post_init__(self) -> None:
        for name, high in (("sec", _INT32), ("nanosec", _NANO)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise ValueError(f"Stamp.{name} must be an integer, got {value!r}")
            low = -_INT32 if name == "sec" else 0
            if not low <= value < high:
                raise ValueError(f"Stamp.{name} must be in [{low}, {high}), got {value}")
        object.__setattr__(self, "sec", int(self.sec))
        object.__setattr__(self, "nanosec", int(self.nanosec))

    @classmethod
    def coerce(cls, value: Stamp | float | tuple[int, int] | list | None) -> Stamp | None:
        """A ``Stamp`` from seconds (float), ``(sec, nanosec)``, a ``Stamp`` or ``None`` (none).

        Seconds are split with ``floor``, so -1.7 s is ``(-2, 300000000)`` as ROS writes it."""
        if value is None or isinstance(value, Stamp):
            return value
        if isinstance(value, (tuple, list)):
            if len(value) != 2:
                raise ValueError(f"a stamp pair must be (sec, nanosec), got {value!r}")
            return cls(*value)
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
            raise ValueError(f"a stamp must be finite seconds or (sec, nanosec), got {value!r}")
        sec = math.floor(value)  # split before scaling: seconds * 1e9 in a float loses the nanoseconds
        nanosec = round((float(value) - sec) * _NANO)
        return cls(sec + nanosec // _NANO, nanosec % _NANO)

    @property
    def seconds(self) -> float:
        return self.sec + self.nanosec / _NANO

    def to_dict(self) -> dict:
        return {"sec": self.sec, "nanosec": self.nanosec}

    def __str__(self) -> str:
        """Exact seconds, ``sec.nnnnnnnnn`` (a float would print an epoch stamp's nanoseconds wrong)."""
        return (
            f"-{-self.sec - 1}.{_NANO - self.nanosec:09d}"
            if self.sec < 0 and self.nanosec
            else f"{self.sec}.{self.nanosec:09d}"
        )


def yaw_to_quaternion(theta: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of a rotation by ``theta`` radians about +z (ROS's order, w last)."""
    return 0.0, 0.0, math.sin(theta / 2.0), math.cos(theta / 2.0)


@dataclass(frozen=True)
class NavGoal:
    """Where to send the base, in ``frame_id``, and how to set the arm when it is there.

    ``x``, ``y`` metres and ``yaw`` radians in the world frame (the result's ``world_pose``);
    ``arm_reach`` metres from the arm's shoulder as the robot config measures it, ``arm_lift``
    the grasp height above the floor in metres (``None`` where the result has none).
    """

    frame_id: str
    stamp: Stamp
    x: float
    y: float
    yaw: float
    arm_reach: float | None = None
    arm_lift: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.frame_id, str) or not self.frame_id.strip():
            raise ValueError(
                f"NavGoal.frame_id must be a non-empty frame name such as 'map', got {self.frame_id!r}"
            )
        for name in ("x", "y", "yaw"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise ValueError(f"NavGoal.{name} must be a finite number, got {value!r}")

    @property
    def quaternion(self) -> tuple[float, float, float, float]:
        return yaw_to_quaternion(self.yaw)

    def pose_stamped(self) -> dict:
        """The goal in ``geometry_msgs/msg/PoseStamped``'s layout (field names and nesting as ROS 2)."""
        qx, qy, qz, qw = self.quaternion
        return {
            "header": {"stamp": self.stamp.to_dict(), "frame_id": self.frame_id},
            "pose": {
                "position": {"x": float(self.x), "y": float(self.y), "z": 0.0},
                "orientation": {"x": qx, "y": qy, "z": qz, "w": qw},
            },
        }

    def to_dict(self) -> dict:
        """``result.json``'s ``nav_goal``: the message, and the arm beside it (PoseStamped has no field for it)."""
        return {"pose_stamped": self.pose_stamped(), "arm_reach": self.arm_reach, "arm_lift": self.arm_lift}

    def to_ros_yaml(self) -> str:
        """The message as YAML ``ros2 topic pub`` takes, the arm's settings as comments (ignored by it)."""
        message = self.pose_stamped()
        stamp, position, orientation = (
            message["header"]["stamp"],
            message["pose"]["position"],
            message["pose"]["orientation"],
        )
        arm = ", ".join(
            f"{name}: {'null' if value is None else repr(float(value))}"
            for name, value in (("arm_reach", self.arm_reach), ("arm_lift", self.arm_lift))
        )
        return (
            "\n".join(
                [
                    "# geometry_msgs/msg/PoseStamped (UniLM-Nav goal); arm, in metres: " + arm,
                    "header:",
                    "  stamp:",
                    f"    sec: {stamp['sec']}",
                    f"    nanosec: {stamp['nanosec']}",
                    f"  frame_id: {json.dumps(self.frame_id)}",  # a JSON string is a YAML double-quoted scalar
                    "pose:",
                    "  position:",
                    *(f"    {k}: {float(v)!r}" for k, v in position.items()),
                    "  orientation:",
                    *(f"    {k}: {float(v)!r}" for k, v in orientation.items()),
                ]
            )
            + "\n"
        )


def goal_from_pose(
    world_pose,
    frame_id: str = DEFAULT_WORLD_FRAME,
    stamp: Stamp | None = None,
    arm_reach: float | None = None,
    arm_lift: float | None = None,
) -> NavGoal:
    """A ``NavGoal`` from a world ``(x, y, theta)``; ``stamp=None`` gives ``0, 0`` (tf2: latest)."""
    x, y, theta = (float(v) for v in world_pose)
    return NavGoal(
        frame_id,
        stamp or Stamp(),
        x,
        y,
        theta,
        None if arm_reach is None else float(arm_reach),
        None if arm_lift is None else float(arm_lift),
    )

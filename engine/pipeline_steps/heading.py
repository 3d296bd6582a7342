"""The pose's heading and its world form: ``Heading`` turns where to stand into a local pose, ``World``
makes it a world pose with the arm's settings. Geometry only, unannounced in the progress lines."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from ..geometry import heading_to_face, local_pose_to_world, world_to_base
from ..geometry.frames import base_pose_to_matrix
from ..pipeline_config import PipelineConfig
from .context import StepContext
from .state import EpisodeState, Step


def face(state: EpisodeState, x: float, y: float) -> float:
    """The heading (rad, the selected view's base frame) that turns the arm at the target from ``(x, y)``."""
    return heading_to_face((x, y), state.target_base[:2], state.robot.arm.mount_angle)


@dataclass(frozen=True)
class HeadingConfig:
    """``source``: ``"geometric"`` (face the target) or ``"mllm"`` (the model's theta where it gave one);
    ``PipelineConfig.heading``."""

    source: str

    def __post_init__(self) -> None:
        if self.source not in ("geometric", "mllm"):
            raise ValueError(f"HeadingConfig.source must be 'geometric' or 'mllm', got {self.source!r}")

    @classmethod
    def of(cls, config: PipelineConfig) -> HeadingConfig:
        return cls(config.heading)


@dataclass(frozen=True)
class Heading(Step):
    """``local_pose`` from ``stand_xy``; a position on the target itself (no direction to face) fails
    the stage that chose it."""

    config: HeadingConfig
    name: ClassVar[str] = "heading"

    def announces(self) -> str | None:
        return None

    def run(self, states: list[EpisodeState], context: StepContext) -> None:
        for s in states:
            x, y = s.stand_xy
            answer = s.pose_answer
            try:
                theta = (
                    answer.theta
                    if self.config.source == "mllm" and answer is not None and answer.theta is not None
                    else face(s, x, y)
                )
            except ValueError as error:
                s.fail(s.stand_stage, str(error))
                continue
            s.result.local_pose = (float(x), float(y), float(theta))


@dataclass(frozen=True)
class World(Step):
    """World pose, and the arm settings: the model's where given, else from the geometry."""

    name: ClassVar[str] = "world"

    def announces(self) -> str | None:
        return None

    def run(self, states: list[EpisodeState], context: StepContext) -> None:
        for s in states:
            s.result.world_pose = local_pose_to_world(s.selected.T_world_base, *s.result.local_pose)
            goal_target = world_to_base(base_pose_to_matrix(*s.result.world_pose), s.target_world)
            reach = getattr(s.pose_answer, "arm_reach", None)
            lift = getattr(s.pose_answer, "arm_lift", None)
            s.result.arm_reach = float(reach) if reach is not None else s.robot.reach_of(goal_target)
            s.result.arm_lift = (
                float(lift) if lift is not None else float(s.target_world[2] + s.robot.arm.gripper_offset)
            )

"""``refinement``: after reaching the pose, ground the target again in the view from there.

Needs a re-observation source (``StepContext.reobserve``: the simulator in ``eval``); without one the
stage is skipped. Best effort: an answer that does not parse or lift keeps the first target.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .. import prompts
from ..geometry import DepthUnavailableError, lift_pixel_to_world, world_to_base
from ..geometry.frames import base_pose_to_matrix
from ..pipeline_result import StageRecord
from .context import StepContext
from .state import EpisodeState, Step


@dataclass(frozen=True)
class Refinement(Step):
    name: ClassVar[str] = "refinement"

    def run(self, states: list[EpisodeState], context: StepContext) -> None:
        if context.reobserve is None:
            for s in states:
                s.result.stages.append(
                    StageRecord(
                        self.name, status="skipped", error="no re-observation source (offline episode)"
                    )
                )
            return
        fmt = context.point_format(self.name)
        views = [context.reobserve(s.episode, s.result.world_pose) for s in states]
        questions = [
            context.point_question(s, self.name, prompts.affordance_prompt(s.episode.task, fmt), v.rgb, fmt)
            for s, v in zip(states, views)
        ]
        for s, view, record in zip(states, views, context.ask(self.name, questions, vote=False)):
            stage = context.stage_record(self.name, record, record.value)
            s.result.stages.append(stage)
            if not record.ok:
                continue  # best effort: keep the first target
            try:
                s.target_world = lift_pixel_to_world(
                    *record.value, view.depth, view.intrinsics, view.T_world_cam
                )
            except (DepthUnavailableError, ValueError) as error:
                stage.status, stage.error = "failed", str(error)
                continue
            s.result.target_world = tuple(float(v) for v in s.target_world)
            goal_target = world_to_base(base_pose_to_matrix(*s.result.world_pose), s.target_world)
            s.result.arm_reach = s.robot.reach_of(goal_target)
            s.result.arm_lift = float(s.target_world[2] + s.robot.arm.gripper_offset)

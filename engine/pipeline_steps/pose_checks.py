"""The pose against the obstacle map and the arm's reach: ``VerifyPose`` re-asks the model once with
the problems named, ``PoseRepair`` moves a rejected pose to the nearest passing one (``pose_repair``).

Both read each episode's obstacle map (``EpisodeState.obstacle_grid``: the caller's, else built from
the K depth views) and record the problems that remain in ``result.pose_problems``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

from .. import prompts
from ..geometry import world_pose_to_local, world_to_base
from ..geometry.frames import base_pose_to_matrix
from ..pipeline_result import StageRecord
from ..pose_check import pose_problems
from ..pose_repair import RepairConfig, repair_pose
from .context import StepContext
from .state import EpisodeState, Step


def _check(states: list[EpisodeState]) -> list[EpisodeState]:
    """States whose pose fails the checks (their problems recorded)."""
    rejected = []
    for s in states:
        s.result.pose_problems = pose_problems(
            s.robot, s.obstacle_grid(), s.result.world_pose, s.target_world
        )
        if s.result.pose_problems:
            rejected.append(s)
    return rejected


@dataclass(frozen=True)
class VerifyPose(Step):
    """Check every pose; ask again, once, for those rejected (``reask``: the steps that make a pose,
    base pose to world, run with the problems as the prompt's feedback), then check those again."""

    reask: tuple[Step, ...]
    name: ClassVar[str] = "verify_pose"

    def run(self, states: list[EpisodeState], context: StepContext) -> None:
        rejected = _check(states)
        if not rejected:
            return
        for s in rejected:
            s.feedback = prompts.pose_feedback(s.result.pose_problems)
        for step in self.reask:
            step.run([s for s in rejected if s.alive], context)
        _check([s for s in rejected if s.alive])


@dataclass(frozen=True)
class PoseRepair(Step):
    """Replace each pose the checks reject by the nearest one that passes; the stage record keeps the
    model's pose and its problems."""

    config: RepairConfig = RepairConfig()
    name: ClassVar[str] = "pose_repair"

    def run(self, states: list[EpisodeState], context: StepContext) -> None:
        for s in states:
            tic = time.perf_counter()
            before = s.result.world_pose
            repair = repair_pose(
                s.robot,
                s.obstacle_grid(),
                before,
                s.target_world,
                self.config,
                start_xy=s.episode.observations[-1].base_pose[:2],
            )
            s.result.stages.append(
                StageRecord(
                    self.name,
                    parsed={"from": list(before), **repair.to_dict()},
                    latency_s=time.perf_counter() - tic,
                )
            )
            s.result.pose_problems = [] if repair.repaired else list(repair.problems)
            if not repair.repaired:
                continue
            s.result.world_pose = repair.pose_world
            s.result.local_pose = world_pose_to_local(s.selected.T_world_base, *repair.pose_world)
            goal_target = world_to_base(base_pose_to_matrix(*repair.pose_world), s.target_world)
            s.result.arm_reach = s.robot.reach_of(goal_target)  # the model's reach was for its own pose

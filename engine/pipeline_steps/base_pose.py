"""Where to stand, in the selected view's base frame: the model's base pose (``BasePose``), a floor
point it grounds and the depth lifts (``FloorPoint``), or no last mile at all (``StayInPlace``).

``BasePose`` and ``FloorPoint`` set ``stand_xy`` (and the model's answer); the ``Heading`` and
``World`` steps after them make the pose. ``StayInPlace`` only turns to face the target.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .. import prompts
from ..formats import get_format
from ..geometry import DepthUnavailableError, lift_pixel_to_base_frame
from ..overlay import draw_red_dot
from ..pipeline_result import StageRecord
from ..stage_asker import Question
from .answers import _medoid
from .context import StepContext
from .heading import face
from .lifting import LiftConfig
from .state import EpisodeState, Step

POSE_FORMAT = get_format("base-pose")


@dataclass(frozen=True)
class BasePose(Step):
    """Ask for the base pose on the selected view with the target's red dot; a state's ``feedback``
    (the verify step's rejection) goes into its prompt."""

    name: ClassVar[str] = "base_pose"

    def run(self, states: list[EpisodeState], context: StepContext) -> None:
        questions = []
        for s in states:
            image = draw_red_dot(s.selected.rgb, *s.pixel)
            text = prompts.base_pose_prompt(
                s.episode.task,
                s.robot,
                s.target_base,
                POSE_FORMAT,
                cot=context.settings.cot,
                feedback=s.feedback,
                view=s.selected,
            )
            questions.append(
                Question(
                    context.request(s, self.name, text, (image,), POSE_FORMAT),
                    parse=lambda g: POSE_FORMAT.parse(g.text),
                    reminder=lambda e: prompts.format_reminder(POSE_FORMAT, e),
                )
            )
        aggregate = lambda answers: _medoid([(a.x, a.y, a) for a in answers])[2]  # noqa: E731
        for s, record in zip(states, context.ask_and_record(self.name, states, questions, aggregate)):
            if record.ok:
                s.pose_answer = record.value
                s.stand_xy, s.stand_stage = (record.value.x, record.value.y), self.name


@dataclass(frozen=True)
class FloorPoint(Step):
    """No base-pose reasoning: the model grounds a floor point, lifted into the base frame, and that is
    where to stand (progress still says ``base_pose``: it answers that question)."""

    config: LiftConfig
    name: ClassVar[str] = "floor_point"

    def announces(self) -> str | None:
        return "base_pose"

    def run(self, states: list[EpisodeState], context: StepContext) -> None:
        fmt = context.point_format(self.name)
        questions = []
        for s in states:
            text = prompts.floor_point_prompt(s.episode.task, fmt, cot=context.settings.cot)
            questions.append(context.point_question(s, self.name, text, s.selected.rgb, fmt))
        for s, record in zip(states, context.ask_and_record(self.name, states, questions, _medoid)):
            if not record.ok:
                continue
            obs = s.selected
            try:
                floor = lift_pixel_to_base_frame(
                    *record.value, obs.depth, obs.intrinsics, obs.T_base_cam, window=self.config.depth_window
                )
            except (DepthUnavailableError, ValueError) as error:
                s.fail(self.name, str(error))
                continue
            s.stand_xy, s.stand_stage = (floor[0], floor[1]), self.name


@dataclass(frozen=True)
class StayInPlace(Step):
    """No last mile: stay where object navigation ended and only turn to face the target (the
    ``base_pose`` stage recorded as skipped, with that pose)."""

    name: ClassVar[str] = "base_pose"

    def run(self, states: list[EpisodeState], context: StepContext) -> None:
        for s in states:
            s.result.local_pose = (0.0, 0.0, face(s, 0.0, 0.0))
            s.result.stages.append(StageRecord(self.name, status="skipped", parsed=list(s.result.local_pose)))

"""How a step asks the model: the backends, the settings every model stage shares, and the record.

``AskConfig`` is the slice of ``PipelineConfig`` all asking steps share (decoding, retries, voting,
chain of thought, constrained decoding, which backend serves which stage); ``StepContext`` builds
requests from it, asks (one batched call per round, ``stage_asker.ask``) and turns each answer into
the stage's ``StageRecord``. Steps get their own settings from their ``config``, never from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .. import prompts
from ..backends.base import Backend
from ..formats import ImageGeometry, get_format
from ..pipeline_config import PipelineConfig
from ..pipeline_result import StageRecord
from ..stage_asker import AnswerRecord, Question, ask
from ..types import ImageSize, Request, SamplingParams
from .answers import _geometry, _pixel, _reading_notes
from .state import EpisodeState, Reobserve


@dataclass(frozen=True)
class AskConfig:
    """The ``PipelineConfig`` fields of the same names (see its docstring), read by ``of``."""

    cot: bool
    constrained: bool
    sampling: SamplingParams
    max_retries: int
    self_consistency: int
    self_consistency_temperature: float
    point_format: str | None
    stage_backends: tuple[tuple[str, str], ...]

    @classmethod
    def of(cls, config: PipelineConfig) -> AskConfig:
        return cls(
            cot=config.cot,
            constrained=config.constrained,
            sampling=config.sampling,
            max_retries=config.max_retries,
            self_consistency=config.self_consistency,
            self_consistency_temperature=config.self_consistency_temperature,
            point_format=config.point_format,
            stage_backends=config.stage_backends,
        )

    def backend_key(self, stage: str) -> str:
        return dict(self.stage_backends).get(stage, "default")


@dataclass(frozen=True)
class StepContext:
    """What a run gives its steps besides the states: backends by key, the asking settings, and the
    re-observation source (``None``: an offline episode)."""

    backends: Mapping[str, Backend]
    settings: AskConfig
    reobserve: Reobserve | None = None

    def backend(self, stage: str) -> Backend:
        return self.backends[self.settings.backend_key(stage)]

    def point_format(self, stage: str):
        """The grounding format of ``stage``'s answers: the config's, else its backend's, else normalized."""
        return get_format(self.settings.point_format or self.backend(stage).coordinate_format or "normalized")

    def request(
        self, state: EpisodeState, stage: str, text: str, images: tuple, answer_format, num_views=None
    ) -> Request:
        """The request for ``stage``; constrained by the format's grammar unless off or chain of thought
        (a one-image grounding grammar knows the image's size as the backend resizes it)."""
        constrained = self.settings.constrained and not self.settings.cot
        geometry = None
        if (
            constrained
            and answer_format is not None
            and answer_format.kind == "grounding"
            and len(images) == 1
        ):
            height, width = images[0].shape[:2]
            resized = self.backend(stage).resized_size(width, height)
            geometry = ImageGeometry.from_sizes(ImageSize(width, height), resized) if resized else None
        grammar = (
            answer_format.grammar(num_views=num_views, geometry=geometry)
            if constrained and answer_format is not None
            else None
        )
        return Request(
            text=text,
            images=images,
            stage=stage,
            sampling=self.settings.sampling,
            grammar=grammar,
            request_id=f"{state.episode.episode_id}/{stage}",
        )

    def ask(
        self, stage: str, questions: list[Question], aggregate=None, vote: bool = True
    ) -> list[AnswerRecord]:
        """Ask ``stage``'s backend, with retries; ``vote``: sample ``self_consistency`` answers each."""
        if not vote:
            return ask(self.backend(stage), questions, self.settings.max_retries)
        return ask(
            self.backend(stage),
            questions,
            self.settings.max_retries,
            samples=self.settings.self_consistency,
            aggregate=aggregate,
            temperature=self.settings.self_consistency_temperature,
        )

    def ask_and_record(
        self, stage: str, states: list[EpisodeState], questions: list[Question], aggregate
    ) -> list[AnswerRecord]:
        """``ask``, then each state's stage record; a question without a usable answer fails its episode."""
        records = self.ask(stage, questions, aggregate)
        for state, record in zip(states, records):
            state.result.stages.append(self.stage_record(stage, record, record.value if record.ok else None))
            if not record.ok:
                state.fail(stage, record.error or "no usable answer")
        return records

    def stage_record(self, stage: str, record: AnswerRecord, parsed) -> StageRecord:
        return StageRecord(
            name=stage,
            status="ok" if record.ok else "failed",
            raw_texts=record.raw_texts,
            parsed=parsed,
            error=record.error,
            retries=record.retries,
            latency_s=record.latency_s,
            model_time_s=record.model_time_s,
            backend=self.settings.backend_key(stage),
            sampling=record.sampling,
            notes=list(record.notes),
        )

    def point_question(self, state: EpisodeState, stage: str, text: str, image: np.ndarray, fmt) -> Question:
        """Ask for one point on ``image``; the record notes any coordinate clipped to its edge."""
        return Question(
            self.request(state, stage, text, (image,), fmt),
            parse=lambda g: _pixel(fmt, g, image, 0),
            reminder=lambda e: prompts.format_reminder(fmt, e),
            notes=lambda g: list(fmt.parse(g.text, _geometry(image, g, 0)).clipped) + _reading_notes(g),
        )

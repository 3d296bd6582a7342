"""``affordance_zoom``: ground the target again on the enlarged crop around the first point.

Best effort: a second answer that does not parse keeps the first point and the episode
(``PipelineConfig``'s docstring says why the zoom helps a small model, and for which task kinds).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .. import prompts
from ..pipeline_config import PipelineConfig
from ..zoom import zoomed_crop
from .answers import _medoid
from .context import StepContext
from .state import EpisodeState, Step


@dataclass(frozen=True)
class ZoomConfig:
    """``factor``: how much the crop is enlarged (``PipelineConfig.affordance_zoom``, > 1); ``tasks``:
    the task kinds that get the second look (``PipelineConfig.affordance_zoom_tasks``)."""

    factor: float
    tasks: tuple[str, ...]

    def __post_init__(self) -> None:
        if not self.factor >= 1.0:  # also refuses NaN
            raise ValueError(f"ZoomConfig.factor must be >= 1 (1: no enlargement), got {self.factor}")

    @classmethod
    def of(cls, config: PipelineConfig) -> ZoomConfig:
        return cls(config.affordance_zoom, config.affordance_zoom_tasks)


@dataclass(frozen=True)
class AffordanceZoom(Step):
    config: ZoomConfig
    name: ClassVar[str] = "affordance_zoom"

    def run(self, states: list[EpisodeState], context: StepContext) -> None:
        states = [s for s in states if s.episode.task.kind in self.config.tasks]
        if not states:  # no leg of a zoomed task kind in this batch
            return
        fmt = context.point_format(self.name)
        questions, windows = [], []
        for s in states:
            crop, window = zoomed_crop(s.selected.rgb, *s.pixel, self.config.factor)
            text = prompts.affordance_prompt(s.episode.task, fmt, cot=context.settings.cot)
            questions.append(context.point_question(s, self.name, text, crop, fmt))
            windows.append(window)
        for s, window, record in zip(states, windows, context.ask(self.name, questions, _medoid)):
            point = window.to_original(*record.value[:2]) if record.ok else None
            s.result.stages.append(context.stage_record(self.name, record, list(point) if point else None))
            if point is not None:
                s.pixel = (float(point[0]), float(point[1]))

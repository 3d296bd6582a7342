"""Which view, and which pixel in it: view selection, affordance grounding, or both in one call.

``ViewSelection`` asks for the best of the K views (``LastView`` takes the last one, the view where
object navigation ended, and records the stage as skipped); ``Affordance`` asks for the point in the
selected view; ``MergedViewAffordance`` asks for the view and the point in one call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .. import prompts
from ..formats import get_format
from ..overlay import draw_view_id
from ..pipeline_result import StageRecord
from ..stage_asker import Question
from ..types import Request
from .answers import _majority, _medoid, _pixel, _read_view, _reading_notes
from .context import StepContext
from .state import EpisodeState, Step

VIEW_FORMAT = get_format("view-id")


def _numbered_views(state: EpisodeState) -> tuple:
    """The K views with their IDs drawn on (the model answers with one)."""
    return tuple(draw_view_id(o.rgb, i) for i, o in enumerate(state.episode.observations))


@dataclass(frozen=True)
class ViewSelection(Step):
    name: ClassVar[str] = "view_selection"

    def run(self, states: list[EpisodeState], context: StepContext) -> None:
        questions = []
        for s in states:
            k = s.episode.num_views
            text = prompts.view_selection_prompt(s.episode.task, k, VIEW_FORMAT, cot=context.settings.cot)
            questions.append(
                Question(
                    context.request(s, self.name, text, _numbered_views(s), VIEW_FORMAT, num_views=k),
                    parse=lambda g, k=k: _read_view(VIEW_FORMAT.parse(g.text, num_views=k).view_id, g, k),
                    reminder=lambda e, k=k: prompts.format_reminder(VIEW_FORMAT, e, k),
                    notes=_reading_notes,
                )
            )
        for s, record in zip(states, context.ask_and_record(self.name, states, questions, _majority)):
            if record.ok:
                s.view = int(record.value)


@dataclass(frozen=True)
class LastView(Step):
    """No view selection: the last view (where object navigation ended), recorded as skipped."""

    name: ClassVar[str] = "view_selection"

    def run(self, states: list[EpisodeState], context: StepContext) -> None:
        for s in states:
            s.view = s.episode.num_views - 1
            s.result.stages.append(StageRecord(self.name, status="skipped", parsed=s.view))


@dataclass(frozen=True)
class Affordance(Step):
    name: ClassVar[str] = "affordance"

    def run(self, states: list[EpisodeState], context: StepContext) -> None:
        fmt = context.point_format(self.name)
        questions = []
        for s in states:
            text = prompts.affordance_prompt(s.episode.task, fmt, cot=context.settings.cot)
            questions.append(context.point_question(s, self.name, text, s.selected.rgb, fmt))
        for s, record in zip(states, context.ask_and_record(self.name, states, questions, _medoid)):
            if record.ok:
                s.pixel = record.value
                s.result.affordance_raw = record.raw_texts[-1]


@dataclass(frozen=True)
class MergedViewAffordance(Step):
    """The view ID and the point in one answer, over all K views."""

    name: ClassVar[str] = "merged"

    def run(self, states: list[EpisodeState], context: StepContext) -> None:
        fmt = context.point_format(self.name)
        cot = context.settings.cot
        questions = []
        for s in states:
            k = s.episode.num_views
            text = prompts.merged_view_affordance_prompt(s.episode.task, k, VIEW_FORMAT, fmt, cot=cot)

            def parse(g, s=s, k=k):
                view = VIEW_FORMAT.parse(g.text, num_views=k).view_id
                return (view, *_pixel(fmt, g, s.episode.observations[view].rgb, view))

            request = Request(
                text=text,
                images=_numbered_views(s),
                stage=self.name,
                sampling=context.settings.sampling,
                grammar=self._grammar(context, fmt, k),
                request_id=f"{s.episode.episode_id}/{self.name}",
            )
            questions.append(
                Question(request, parse=parse, reminder=lambda e: prompts.format_reminder(fmt, e))
            )
        aggregate = lambda values: _medoid([(u, v, view) for view, u, v in values])  # noqa: E731
        for s, record in zip(states, context.ask_and_record(self.name, states, questions, aggregate)):
            if record.ok:
                u, v, view = record.value
                s.view, s.pixel = int(view), (u, v)
                s.result.affordance_raw = record.raw_texts[-1]

    @staticmethod
    def _grammar(context: StepContext, fmt, num_views: int):
        if not context.settings.constrained or context.settings.cot:
            return None
        from ..grammar_ops import concat_grammars

        return concat_grammars([VIEW_FORMAT.grammar(num_views=num_views), fmt.grammar()])

"""The interface every answer format offers, and the guarantee that parsing never crashes.

A format is one grammar a model answers in (``qwen3-vl``, ``view-id``, ...). It can

- ``parse`` a model's text into a typed answer in pixels / metres, raising only ``FormatParseError``;
- ``format_answer`` a typed answer into the canonical text (``data_gen`` writes supervision targets
  with it, so ``parse(format_answer(x)) == x`` up to the format's rounding);
- give a ``grammar`` for constrained decoding (xgrammar's JSON-schema subset, or a regex) and the
  one-sentence ``instruction`` prompts embed, so the model is asked for exactly what is parsed.

Formats are stateless; the registry hands out one shared instance per name.

Input limits: every scan here is linear in the text, and two caps bound the work and what an error
can carry. A text over ``MAX_TEXT_CHARS`` is refused before anything reads it; reasoning is split
off by regular expressions, and an answer part over ``MAX_ANSWER_CHARS`` is refused before the
character-level scanners see it. Both are typed ``FormatParseError`` failures naming the length.
``docs/robustness.md`` has the parse times by input size (``python -m unilm_nav.engine.formats.parse_bench``).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import ClassVar

from ..types import Grammar
from .conventions import CoordinateConvention
from .errors import AnswerRejected, FormatParseError, excerpt
from .text_cleanup import split_reasoning
from .types import BasePoseAnswer, GroundingAnswer, ImageGeometry, ViewChoice

Answer = GroundingAnswer | ViewChoice | BasePoseAnswer

KINDS = ("grounding", "view-id", "base-pose")

MAX_TEXT_CHARS = 2_000_000
"""The longest model text ``parse`` reads, reasoning included (far above any output the registry's
``max_new_tokens`` and ``thinking_budget`` allow; a few characters per token)."""
MAX_ANSWER_CHARS = 100_000
"""The longest answer part (after reasoning, inside ``<answer>``) the scanners read; a grounding,
view or pose answer is tens of characters, a list of points a few thousand."""


@dataclass(frozen=True)
class ParseOutcome:
    """The non-raising form of a parse: ``value`` when ``ok``, else ``error``."""

    ok: bool
    value: Answer | None = None
    error: FormatParseError | None = None


def answer_part(text: str) -> str:
    """The text after reasoning (see ``text_cleanup.split_reasoning``); rejects unclosed ``<think>``."""
    split = split_reasoning(text)
    if not split.reasoning_closed:
        raise AnswerRejected(
            "the answer is missing: '<think>' was opened and never closed (output cut off while "
            "reasoning? raise max_new_tokens or lower thinking_budget)"
        )
    answer = split.answer.strip()
    if len(answer) > MAX_ANSWER_CHARS:
        raise AnswerRejected(
            f"the answer part is {len(answer)} characters, over the {MAX_ANSWER_CHARS}-character limit "
            "(MAX_ANSWER_CHARS) for one answer: a model repeating itself until max_new_tokens?"
        )
    return answer


class AnswerFormat(abc.ABC):
    """Base class of all answer formats; subclasses implement ``_parse`` and the three writers."""

    name: ClassVar[str]
    kind: ClassVar[str]
    convention: ClassVar[CoordinateConvention | None] = None
    carries_labels: ClassVar[bool] = False
    """Whether ``format_answer`` writes labels (so they survive a round trip)."""

    def parse(self, text: str, geometry: ImageGeometry | None = None, num_views: int | None = None) -> Answer:
        """Read ``text`` (the full model output); raises ``FormatParseError`` and nothing else."""
        if not isinstance(text, str):
            raise FormatParseError(
                self.name, f"the answer must be a str, got {type(text).__name__}", excerpt(text)
            )
        if len(text) > MAX_TEXT_CHARS:
            raise FormatParseError(
                self.name,
                f"the model text is {len(text)} characters, over the {MAX_TEXT_CHARS}-character limit "
                "(MAX_TEXT_CHARS); no answer is that long",
                text,
            )
        try:
            return self._parse(text, geometry, num_views)
        except FormatParseError:
            raise
        except AnswerRejected as error:
            raise FormatParseError(self.name, error.reason, text) from None
        except Exception as error:  # a parser bug must still reach the pipeline as a typed failure
            reason = f"internal parser error: {type(error).__name__}: {error}"
            raise FormatParseError(self.name, reason, text) from error

    def try_parse(
        self, text: str, geometry: ImageGeometry | None = None, num_views: int | None = None
    ) -> ParseOutcome:
        """``parse`` without raising, for retry loops that want a value either way."""
        try:
            return ParseOutcome(ok=True, value=self.parse(text, geometry, num_views))
        except FormatParseError as error:
            return ParseOutcome(ok=False, error=error)

    @abc.abstractmethod
    def _parse(self, text: str, geometry: ImageGeometry | None, num_views: int | None) -> Answer:
        """Parse; raise ``AnswerRejected`` (or ``FormatParseError``) on a malformed answer."""

    @abc.abstractmethod
    def format_answer(self, value: Answer, geometry: ImageGeometry | None = None) -> str:
        """The canonical answer text for ``value``; ``ValueError`` if it cannot be written."""

    @abc.abstractmethod
    def grammar(self, num_views: int | None = None, geometry: ImageGeometry | None = None) -> Grammar | None:
        """An output constraint for the canonical answer, or ``None`` if the format has none."""

    @abc.abstractmethod
    def instruction(self, num_views: int | None = None) -> str:
        """One sentence telling the model the exact answer format."""

    def __repr__(self) -> str:
        return f"<answer format {self.name!r} ({self.kind})>"

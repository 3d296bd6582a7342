"""What all grounding formats share: parse any recognised shape, then write their own canonical one.

Parsing is the same for every grounding format (``coordinate_extraction`` reads every shape the
families are seen to drift into); what a format fixes is its coordinate convention and the
canonical text it writes. Two canonical shapes exist, and each has a base class here:

- ``JsonListGroundingFormat``: ``[{"point_2d": [x, y], "label": ".."}, {"bbox_2d": [..], ...}]`` (Qwen);
- ``TupleListGroundingFormat``: ``[(x, y), ...]`` and ``[x1, y1, x2, y2]`` (RoboBrain).
"""

from __future__ import annotations

import abc
import json
from collections.abc import Sequence
from typing import Any

from ..types import Grammar
from .base import AnswerFormat, answer_part
from .conventions import CoordinateConvention, from_pixels, model_extent, to_pixels
from .coordinate_extraction import extract_items
from .errors import AnswerRejected

# Constrained answers bound the label so a weak model cannot spend its token budget inside it, and
# keep it to printable characters: xgrammar's bounded-length string rule admits control characters
# (seen: a backspace) that strict JSON readers reject.
MAX_LABEL_LENGTH = 32
LABEL_PATTERN = r"^[A-Za-z0-9 ,.'/_()+&:-]{0,%d}$" % MAX_LABEL_LENGTH
from .types import GroundingAnswer, ImageGeometry, PixelBox, PixelPoint

Numbers = Sequence[float]


def as_grounding_answer(value: Any) -> GroundingAnswer:
    """Accept a ``GroundingAnswer``, or a bare ``PixelPoint`` / ``PixelBox`` (unlabelled)."""
    if isinstance(value, GroundingAnswer):
        return value
    if isinstance(value, PixelPoint):
        return GroundingAnswer(points=(value,), boxes=(), labels=("",))
    if isinstance(value, PixelBox):
        return GroundingAnswer(points=(), boxes=(value,), labels=("",))
    raise TypeError(f"a grounding format writes a GroundingAnswer, PixelPoint or PixelBox, got {value!r}")


class GroundingFormat(AnswerFormat):
    """Points and boxes in one ``convention``; subclasses choose the canonical text."""

    kind = "grounding"
    example: str = "[(x, y)]"

    def _parse(self, text: str, geometry: ImageGeometry | None, num_views: int | None) -> GroundingAnswer:
        answer = answer_part(text)
        items = extract_items(answer)
        if not items:
            raise AnswerRejected(f"no point or box found in the answer; expected {self.example}")
        points, boxes, point_labels, box_labels, clipped = [], [], [], [], []
        for index, item in enumerate(items):
            item_clipped: list[str] = []
            try:
                corners = [
                    to_pixels(self.convention, x, y, geometry, item_clipped)
                    for x, y in zip(*[iter(item.values)] * 2)
                ]
            except AnswerRejected as error:
                values = ", ".join(f"{v:g}" for v in item.values)
                raise AnswerRejected(f"{item.kind} {index} [{values}]: {error.reason}") from None
            clipped += [f"{item.kind} {index}: {note}" for note in item_clipped]
            if item.kind == "point":
                points.append(PixelPoint(*corners[0]))
                point_labels.append(item.label)
            else:
                (u1, v1), (u2, v2) = corners
                boxes.append(PixelBox(min(u1, u2), min(v1, v2), max(u1, u2), max(v1, v2)))
                box_labels.append(item.label)
        labels = tuple(point_labels + box_labels)
        return GroundingAnswer(
            tuple(points), tuple(boxes), labels, raw=text, answer_text=answer, clipped=tuple(clipped)
        )

    def format_answer(self, value: Any, geometry: ImageGeometry | None = None) -> str:
        answer = as_grounding_answer(value)
        if not answer.points and not answer.boxes:
            raise ValueError(f"{self.name}: nothing to write, the answer has no points and no boxes")
        points = [from_pixels(self.convention, p.u, p.v, geometry) for p in answer.points]
        boxes = [
            from_pixels(self.convention, b.u1, b.v1, geometry)
            + from_pixels(self.convention, b.u2, b.v2, geometry)
            for b in answer.boxes
        ]
        return self._render(points, boxes, answer.point_labels, answer.box_labels)

    @abc.abstractmethod
    def _render(
        self,
        points: list[Numbers],
        boxes: list[Numbers],
        point_labels: Sequence[str],
        box_labels: Sequence[str],
    ) -> str:
        """The canonical text for points and boxes already in model units."""

    def _coordinate_bound(self, geometry: ImageGeometry | None) -> int | float:
        """The largest legal model coordinate, for grammars (both axes share one bound). Absolute
        pixels without a known resized size: four digits, as the tuple grammars allow (a random or
        confused model would otherwise spend its whole budget on one number)."""
        if self.convention is CoordinateConvention.ABSOLUTE_RESIZED:
            if geometry is None or not geometry.has_resized:
                return 9999
            return max(geometry.resized_width, geometry.resized_height)
        x_max, _ = model_extent(self.convention, geometry)
        return int(x_max) if self.convention.integer else x_max


class JsonListGroundingFormat(GroundingFormat):
    """Qwen's JSON list of ``{"point_2d": [x, y], "label": ...}`` / ``{"bbox_2d": [...], ...}``."""

    carries_labels = True
    example = '[{"point_2d": [x, y], "label": "..."}]'

    def _render(self, points, boxes, point_labels, box_labels) -> str:
        entries = [{"point_2d": list(p), "label": label} for p, label in zip(points, point_labels)]
        entries += [{"bbox_2d": list(b), "label": label} for b, label in zip(boxes, box_labels)]
        return json.dumps(entries, ensure_ascii=False)

    def grammar(self, num_views: int | None = None, geometry: ImageGeometry | None = None) -> Grammar:
        """One labelled point with integer coordinates (bounded when the range is known)."""
        coordinate: dict[str, Any] = {
            "type": "integer",
            "minimum": 0,
            "maximum": int(self._coordinate_bound(geometry)),
        }
        point = {"type": "array", "items": coordinate, "minItems": 2, "maxItems": 2}
        entry = {
            "type": "object",
            "properties": {"point_2d": point, "label": {"type": "string", "pattern": LABEL_PATTERN}},
            "required": ["point_2d", "label"],
            "additionalProperties": False,
        }
        return Grammar(
            kind="json_schema", value={"type": "array", "items": entry, "minItems": 1, "maxItems": 1}
        )


class TupleListGroundingFormat(GroundingFormat):
    """RoboBrain's ``[(x, y), ...]`` points and ``[x1, y1, x2, y2]`` boxes; no labels."""

    example = "[(x, y)]"

    def _render(self, points, boxes, point_labels, box_labels) -> str:
        if not points and len(boxes) == 1:
            return "[{}, {}, {}, {}]".format(*boxes[0])  # RoboBrain's grounding/affordance answer
        parts = ["({}, {})".format(*p) for p in points] + ["[{}, {}, {}, {}]".format(*b) for b in boxes]
        return "[" + ", ".join(parts) + "]"

    max_points = 1  # how many points the grammar lets an answer list (the pipeline acts on the first)

    def grammar(self, num_views: int | None = None, geometry: ImageGeometry | None = None) -> Grammar:
        """``[(x, y)]``, or up to ``max_points`` tuples where the family's own prompt asks for a list;
        0-1000 formats bound the digits exactly."""
        if self.convention is CoordinateConvention.NATIVE_1000:
            number = r"(?:1000|\d{1,3})"
        else:
            number = r"\d{1,4}"
        point = rf"\({number}, {number}\)"
        more = rf"(?:, {point}){{0,{self.max_points - 1}}}" if self.max_points > 1 else ""
        return Grammar(kind="regex", value=rf"\[{point}{more}\]")

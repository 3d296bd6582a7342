"""``view-id``: which of the K views the model chose, ``{"ID": k}`` with ``0 <= k < K``.

Accepted besides the canonical object: other keys (``id``, ``view``, ``view_id``, ...), numeric
strings (``{"ID": "2"}``), ``ID: 2`` / ``view 2`` in prose, or a bare integer answer. When prose names
several different views without one object saying which, the answer is rejected as ambiguous rather
than guessed. An ID outside ``0..K-1`` (often a 1-based answer) is rejected, naming K.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

from ..types import Grammar
from .base import AnswerFormat, answer_part
from .errors import AnswerRejected, excerpt, shorten
from .lenient_json import iter_objects, scan_values
from .text_cleanup import preferred_regions
from .types import ImageGeometry, ViewChoice

_VIEW_KEYS = frozenset(
    (
        "id",
        "view",
        "view_id",
        "viewid",
        "view_index",
        "selected_view",
        "best_view",
        "chosen_view",
        "image_id",
        "image_index",
    )
)
# Each whitespace run is matched by one ``\s*``: adjacent optional parts each followed by their own
# ``\s*`` (``\s*#?\s*``) would try every split of a long run of spaces (cubic in its length).
_STRING_ID = re.compile(r"\s*(?:(?:view|image)\s*)?(?:#\s*)?(-?\d+)\s*", re.IGNORECASE)
_PROSE_ID = re.compile(r"\bID\b\s*(?:(?:[:=#]|is)\s*)?(?:[\"']\s*)?(-?\d+)\b", re.IGNORECASE)
_PROSE_VIEW = re.compile(r"\b(?:view|image)\s*(?:id\s*)?(?:#\s*)?(-?\d+)\b", re.IGNORECASE)
_LISTED_IDS = 8  # how many of the views an ambiguous answer names the error lists
_BARE_INTEGER = re.compile(r"[^\w-]*(-?\d+)[^\w]*")


def _view_id_value(key: str, value: Any) -> int:
    if isinstance(value, bool):
        raise AnswerRejected(f"{shorten(key)}={value!r} is not a view ID (expected an integer)")
    if isinstance(value, int):
        return value
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return int(value)
    if isinstance(value, str):
        match = _STRING_ID.fullmatch(value)
        if match:
            return _integer(match.group(1))
    raise AnswerRejected(f"{shorten(key)}={excerpt(value, 60)} is not a view ID (expected an integer)")


def _integer(digits: str) -> int:
    """A view ID's digits as an int; refused past 20 digits (``int`` refuses over 4300, no K is that big)."""
    if len(digits.lstrip("-")) > 20:
        raise AnswerRejected(f"view ID {excerpt(digits, 30)} is out of range: {len(digits)} digits")
    return int(digits)


def _structured_id(answer: str) -> int | None:
    regions = preferred_regions(answer)
    nodes = [node for offset, region in regions for node in scan_values(region, offset)]
    candidates = [
        (key, value)
        for obj in iter_objects(nodes or scan_values(answer))
        for key, value in obj.pairs
        if key is not None and key.strip().lower() in _VIEW_KEYS
    ]
    if not candidates:
        return None
    key, value = candidates[-1]  # the final answer comes last
    return _view_id_value(key, value)


def _prose_id(answer: str) -> int | None:
    for pattern in (_PROSE_ID, _PROSE_VIEW):
        found = [_integer(match.group(1)) for match in pattern.finditer(answer)]
        named = sorted(set(found))
        if len(named) > 1:
            listed = ", ".join(map(str, named[:_LISTED_IDS])) + (
                f", ... ({len(named)} in all)" if len(named) > _LISTED_IDS else ""
            )
            raise AnswerRejected(
                f'the answer names several views ({listed}) and no object says which one; expected {{"ID": k}}'
            )
        if found:
            return found[0]
    match = _BARE_INTEGER.fullmatch(answer)
    return _integer(match.group(1)) if match else None


def _check_num_views(num_views: Any) -> int | None:
    if num_views is None:
        return None
    if isinstance(num_views, bool) or not isinstance(num_views, int) or num_views < 1:
        raise AnswerRejected(f"num_views must be a positive integer (--num-views), got {num_views!r}")
    return num_views


class ViewIdFormat(AnswerFormat):
    name = "view-id"
    kind = "view-id"

    def _parse(self, text: str, geometry: ImageGeometry | None, num_views: int | None) -> ViewChoice:
        count = _check_num_views(num_views)
        answer = answer_part(text)
        view_id = _structured_id(answer)
        if view_id is None:
            view_id = _prose_id(answer)
        if view_id is None:
            raise AnswerRejected('no view ID found; expected {"ID": k}')
        if view_id < 0 or (count is not None and view_id >= count):
            valid = f"0..{count - 1} for K={count} views" if count is not None else "0 or more"
            raise AnswerRejected(f"view ID {view_id} is out of range: valid IDs are {valid}")
        return ViewChoice(view_id=view_id, raw=text, answer_text=answer)

    def format_answer(self, value: Any, geometry: ImageGeometry | None = None) -> str:
        view_id = value.view_id if isinstance(value, ViewChoice) else value
        if isinstance(view_id, bool) or not isinstance(view_id, int) or view_id < 0:
            raise ValueError(f"view-id writes a ViewChoice or a non-negative int, got {value!r}")
        return json.dumps({"ID": view_id})

    def grammar(self, num_views: int | None = None, geometry: ImageGeometry | None = None) -> Grammar:
        """``{"ID": k}`` with k one of ``0..K-1`` (any non-negative integer when K is unknown)."""
        if num_views is not None and (
            isinstance(num_views, bool) or not isinstance(num_views, int) or num_views < 1
        ):
            raise ValueError(f"num_views must be a positive integer, got {num_views!r}")
        view = {"type": "integer", "minimum": 0}
        if num_views is not None:
            view = {"type": "integer", "enum": list(range(num_views))}
        schema = {
            "type": "object",
            "properties": {"ID": view},
            "required": ["ID"],
            "additionalProperties": False,
        }
        return Grammar(kind="json_schema", value=schema)

    def instruction(self, num_views: int | None = None) -> str:
        span = f" (0 to {num_views - 1})" if num_views else ""
        return f'Answer with JSON {{"ID": k}} where k is the integer ID of the chosen view{span}.'

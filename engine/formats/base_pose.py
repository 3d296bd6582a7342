"""``base-pose``: the goal base pose ``{"x", "y", "theta", "arm_reach", "arm_lift"}``.

In the selected view's robot base frame (REP-103: x forward, y left), metres and radians, theta
counter-clockwise. ``x`` and ``y`` are required; the others are ``None`` when missing. NaN and
infinities are rejected, as is ``|theta| > 2*pi``: such a value is almost always degrees, and
wrapping it would send the robot the wrong way. Reach and lift limits belong to the robot config.
Aliases read: ``yaw``/``heading`` for theta, ``reach`` and ``lift`` for the arm values. Of several
objects with x and y the last is taken (the final answer comes last); of duplicate keys, the last.
"""

from __future__ import annotations

import json
import math
from typing import Any

from ..types import Grammar
from .base import AnswerFormat, answer_part
from .errors import AnswerRejected, excerpt
from .lenient_json import JsonObject, as_number, iter_objects, scan_values
from .text_cleanup import preferred_regions
from .types import BasePoseAnswer, ImageGeometry

FIELDS = ("x", "y", "theta", "arm_reach", "arm_lift")
_ALIASES = {
    "x": "x",
    "y": "y",
    "theta": "theta",
    "yaw": "theta",
    "heading": "theta",
    "arm_reach": "arm_reach",
    "reach": "arm_reach",
    "arm_lift": "arm_lift",
    "lift": "arm_lift",
}
THETA_LIMIT = 2.0 * math.pi + 1e-6
_DECIMALS = 3


def _fields(obj: JsonObject) -> dict[str, Any]:
    found: dict[str, Any] = {}
    for key, value in obj.pairs:
        field = _ALIASES.get(key.strip().lower()) if key is not None else None
        if field is not None:
            found[field] = value  # duplicates: the last one wins, as in json.loads
    return found


def _number(field: str, value: Any, required: bool) -> float | None:
    if value is None and not required:
        return None
    number = as_number(value)
    if number is None:
        raise AnswerRejected(f"{field}={excerpt(value, 60)} is not a number (metres or radians)")
    if not math.isfinite(number):
        raise AnswerRejected(f"{field}={number!r} is not a finite number")
    if field == "theta" and abs(number) > THETA_LIMIT:
        raise AnswerRejected(
            f"theta={number:g} is outside [-2*pi, 2*pi] radians (did the model answer in degrees?)"
        )
    return number


class BasePoseFormat(AnswerFormat):
    name = "base-pose"
    kind = "base-pose"

    def _parse(self, text: str, geometry: ImageGeometry | None, num_views: int | None) -> BasePoseAnswer:
        answer = answer_part(text)
        regions = preferred_regions(answer)
        nodes = [node for offset, region in regions for node in scan_values(region, offset)]
        objects = [_fields(obj) for obj in iter_objects(nodes or scan_values(answer))]
        complete = [fields for fields in objects if "x" in fields and "y" in fields]
        if not complete:
            partial = [fields for fields in objects if fields]
            if partial:
                missing = [name for name in ("x", "y") if name not in partial[-1]]
                raise AnswerRejected(f"the pose object has no {' or '.join(missing)} (x and y are required)")
            raise AnswerRejected(
                'no JSON object with "x" and "y" found; expected {"x": .., "y": .., "theta": ..}'
            )
        fields = complete[-1]
        values = {name: _number(name, fields.get(name), required=name in ("x", "y")) for name in FIELDS}
        return BasePoseAnswer(**values, raw=text, answer_text=answer)

    def format_answer(self, value: Any, geometry: ImageGeometry | None = None) -> str:
        if not isinstance(value, BasePoseAnswer):
            raise TypeError(f"base-pose writes a BasePoseAnswer, got {value!r}")
        out: dict[str, float] = {}
        for name in FIELDS:
            number = getattr(value, name)
            if number is None:
                continue
            try:
                number = _number(name, number, required=True)
            except AnswerRejected as error:
                raise ValueError(f"BasePoseAnswer.{error.reason}") from None
            out[name] = round(number, _DECIMALS) + 0.0  # + 0.0 turns -0.0 into 0.0
        return json.dumps(out)

    def grammar(self, num_views: int | None = None, geometry: ImageGeometry | None = None) -> Grammar:
        """All five numbers in ``format_answer``'s order, each with bounded digits.

        A regex rather than a JSON schema: a schema's ``number`` admits unbounded digits, and a weak
        model then writes digits until ``max_new_tokens`` cuts the answer off. Positions within
        +-99.999 m, theta and arm values within 0-9.999 (theta signed); 3 decimals as written here.
        """
        signed = r"-?\d{1,2}(?:\.\d{1,3})?"
        angle = r"-?[0-3](?:\.\d{1,3})?"
        unsigned = r"\d(?:\.\d{1,3})?"
        parts = [
            ("x", signed),
            ("y", signed),
            ("theta", angle),
            ("arm_reach", unsigned),
            ("arm_lift", unsigned),
        ]
        body = ", ".join(f'"{name}": {pattern}' for name, pattern in parts)
        return Grammar(kind="regex", value=r"\{" + body + r"\}")

    def instruction(self, num_views: int | None = None) -> str:
        return (
            'Answer with JSON {"x": x, "y": y, "theta": theta, "arm_reach": r, "arm_lift": h} giving the '
            "goal base pose in the selected view's robot base frame (x forward and y left in metres, "
            "theta counter-clockwise in radians) and the arm reach and lift in metres."
        )

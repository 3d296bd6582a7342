"""Answer formats: how each model family writes points, boxes, view IDs and base poses.

Map (read ``base.py`` and ``grounding.py`` first):

- ``types.py``        typed results in pixels / metres (``GroundingAnswer``, ``ViewChoice``,
                      ``BasePoseAnswer``) and ``ImageGeometry``
- ``errors.py``       ``FormatParseError`` (the only thing ``parse`` raises), ``UnknownFormatError``
- ``conventions.py``  ``CoordinateConvention``: native 0-1000, normalized, absolute-resized pixels
- ``text_cleanup.py`` reasoning / ``<answer>`` / fence / ``<tool_call>`` handling
- ``lenient_json.py`` truncation-aware tolerant JSON/tuple scanner
- ``coordinate_extraction.py`` every point/box shape the families produce -> model-unit items
- ``base.py``         ``AnswerFormat`` interface, ``ParseOutcome``
- ``grounding.py``    shared grounding parse + the JSON-list and tuple-list canonical shapes
- one file per format: ``qwen3_vl``, ``qwen2_5_vl``, ``robobrain2_0``, ``robobrain2_5``,
  ``normalized``, ``view_id``, ``base_pose``
- ``registry.py``     name -> lazily imported format; ``cli_parse.py`` the ``unilm-nav parse`` stage
- ``parse_bench.py``  parse time vs input size on adversarial answers (``docs/robustness.md``)

Usage::

    fmt = get_format("qwen3-vl")
    answer = fmt.parse(text, ImageGeometry(640, 480))      # GroundingAnswer, pixels
    target_text = fmt.format_answer(answer, ImageGeometry(640, 480))
"""

from __future__ import annotations

from .base import Answer, AnswerFormat, ParseOutcome
from .conventions import CoordinateConvention, from_pixels, to_pixels
from .errors import FormatParseError, UnknownFormatError
from .registry import format_names, get_format, register_format
from .types import BasePoseAnswer, GroundingAnswer, ImageGeometry, PixelBox, PixelPoint, ViewChoice


def parse_answer(
    format_name: str, text: str, geometry: ImageGeometry | None = None, num_views: int | None = None
) -> Answer:
    """``get_format(format_name).parse(...)``; raises ``FormatParseError`` (or ``UnknownFormatError``)."""
    return get_format(format_name).parse(text, geometry, num_views)


def try_parse(
    format_name: str | AnswerFormat,
    text: str,
    geometry: ImageGeometry | None = None,
    num_views: int | None = None,
) -> ParseOutcome:
    """Non-raising parse for retry loops; an unknown format name still raises ``UnknownFormatError``."""
    answer_format = get_format(format_name) if isinstance(format_name, str) else format_name
    return answer_format.try_parse(text, geometry, num_views)


__all__ = [
    "Answer",
    "AnswerFormat",
    "BasePoseAnswer",
    "CoordinateConvention",
    "FormatParseError",
    "GroundingAnswer",
    "ImageGeometry",
    "ParseOutcome",
    "PixelBox",
    "PixelPoint",
    "UnknownFormatError",
    "ViewChoice",
    "format_names",
    "from_pixels",
    "get_format",
    "parse_answer",
    "register_format",
    "to_pixels",
    "try_parse",
]

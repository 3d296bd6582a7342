"""``unilm-nav parse``: read one model answer, print what it means in pixels (or metres) as JSON.

For checking a backend's raw output by hand and in shell pipelines. ``run`` returns the JSON-able
dict; the CLI's ``main`` reads stdin, prints ``run``'s dict on stdout, and on ``FormatParseError``
prints ``error.to_dict()`` on stderr and exits non-zero. Result dicts, all with ``format`` and
``kind``:

- grounding: ``points`` ``[[u, v], ...]``, ``boxes`` ``[[u1, v1, u2, v2], ...]``, ``labels`` (one per
  point then per box), ``target`` (first point, else first box centre), ``answer_text``;
- view-id: ``view_id``, ``answer_text``;
- base-pose: ``x``, ``y``, ``theta``, ``arm_reach``, ``arm_lift`` (``null`` when missing), ``answer_text``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from .registry import get_format
from .types import ImageGeometry


@dataclass(frozen=True)
class ParseConfig:
    """What ``unilm-nav parse`` needs: the format and the sizes its convention depends on.

    ``width``/``height`` (the image as stored) are required by grounding formats;
    ``resized_width``/``resized_height`` (what the vision encoder saw) by the absolute-pixel ones
    (``qwen2.5-vl``, ``robobrain2.0``); ``num_views`` bounds ``view-id`` answers.
    """

    format: str
    width: int | None = None
    height: int | None = None
    resized_width: int | None = None
    resized_height: int | None = None
    num_views: int | None = None

    def geometry(self) -> ImageGeometry | None:
        if self.width is None and self.height is None:
            if self.resized_width is not None or self.resized_height is not None:
                raise ValueError("--resized-width/--resized-height need --width and --height too")
            return None
        if self.width is None or self.height is None:
            missing = "--width" if self.width is None else "--height"
            raise ValueError(
                f"{missing} is missing: give both --width and --height (pixels of the stored image)"
            )
        return ImageGeometry(self.width, self.height, self.resized_width, self.resized_height)


def run(cfg: ParseConfig, text: str) -> dict[str, Any]:
    """Parse ``text`` with ``cfg.format``; returns the result dict described in the module docstring.

    Raises ``UnknownFormatError`` / ``ValueError`` for a bad config, ``FormatParseError`` for a bad answer.
    """
    answer_format = get_format(cfg.format)
    answer = answer_format.parse(text, geometry=cfg.geometry(), num_views=cfg.num_views)
    return {"format": answer_format.name, **answer.to_dict()}


def config_to_dict(cfg: ParseConfig) -> dict[str, Any]:
    """The resolved config as JSON-able dict (saved beside outputs, as every stage does)."""
    return asdict(cfg)

"""``normalized``: the paper's ``{"u": 0.43, "v": 0.61}``, fractions of the image size.

Resolution-free like 0-1000, but with the names the UniLM-Nav paper prompts with: ``u`` across from
the left edge, ``v`` down from the top, ``u_px = u * W``. Canonical answers use 3 decimals (a
fifth of a pixel on a 640-wide image is below the model's precision). Several points are written as
a list of such objects and boxes as ``{"bbox": [u1, v1, u2, v2]}``, so any ``GroundingAnswer``
round-trips, although prompts ask for one point.
"""

from __future__ import annotations

import json
from typing import Any

from ..types import Grammar
from .conventions import CoordinateConvention
from .grounding import GroundingFormat
from .types import ImageGeometry


class NormalizedFormat(GroundingFormat):
    name = "normalized"
    convention = CoordinateConvention.NORMALIZED
    example = '{"u": 0.43, "v": 0.61}'

    def _render(self, points, boxes, point_labels, box_labels) -> str:
        entries: list[dict[str, Any]] = [{"u": u, "v": v} for u, v in points]
        entries += [{"bbox": list(b)} for b in boxes]
        return json.dumps(entries[0] if len(entries) == 1 else entries)

    def grammar(self, num_views: int | None = None, geometry: ImageGeometry | None = None) -> Grammar:
        """``{"u": u, "v": v}`` with at most 3 decimals in [0, 1] (a regex: a schema ``number`` admits
        unbounded digits, which a weak model writes until its token budget runs out)."""
        fraction = r"(?:0(?:\.\d{1,3})?|1(?:\.0{1,3})?)"
        return Grammar(kind="regex", value=r'\{"u": ' + fraction + r', "v": ' + fraction + r"\}")

    def instruction(self, num_views: int | None = None) -> str:
        return (
            'Answer with JSON {"u": u, "v": v} where u and v are numbers between 0 and 1 with 3 decimals: '
            "the point's distance from the left edge as a fraction of the image width (u) and from the "
            "top edge as a fraction of the image height (v)."
        )

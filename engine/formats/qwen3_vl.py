"""``qwen3-vl``: Qwen3-VL's JSON list, coordinates 0-1000 relative to the original image.

Qwen3-VL (and RoboBrain 2.5's JSON prompts, and Qwen2-VL's ``<|box_start|>`` tokens) answer on a
fixed 0-1000 grid whatever the input resolution, so no resize information is needed:
``u_px = x / 1000 * W``. Seen answers: ```` ```json ```` fences, tab-indented lists, prose before a
tool call, custom keys (``bbox``, ``result``, ``coordinate``), duplicate keys, truncation.
"""

from __future__ import annotations

from .conventions import CoordinateConvention
from .grounding import JsonListGroundingFormat


class Qwen3VLFormat(JsonListGroundingFormat):
    name = "qwen3-vl"
    convention = CoordinateConvention.NATIVE_1000

    def instruction(self, num_views: int | None = None) -> str:
        return (
            'Answer with JSON [{"point_2d": [x, y], "label": "..."}] where x and y are integers in 0-1000 '
            "relative to the image width and height (x from the left edge, y from the top edge)."
        )

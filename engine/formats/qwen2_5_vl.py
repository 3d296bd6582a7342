"""``qwen2.5-vl``: Qwen2.5-VL's JSON list, in absolute pixels of the *resized* input.

Qwen2.5-VL answers in pixels of the image its vision encoder saw after ``smart_resize`` (sides
rounded to multiples of 28 within the pixel budget), not of the image the caller stored: the
cookbook's boxes reach x=644 on a 640-wide photo resized to 644. So ``u_px = x * W / resized_W``, and
the parse needs ``ImageGeometry.resized_width/height`` (``Generation.resized_sizes``).
"""

from __future__ import annotations

from .conventions import CoordinateConvention
from .grounding import JsonListGroundingFormat


class Qwen25VLFormat(JsonListGroundingFormat):
    name = "qwen2.5-vl"
    convention = CoordinateConvention.ABSOLUTE_RESIZED

    def instruction(self, num_views: int | None = None) -> str:
        return (
            'Answer with JSON [{"point_2d": [x, y], "label": "..."}] where x and y are integer pixel '
            "coordinates in the image (x from the left edge, y from the top edge)."
        )

"""``robobrain2.0``: RoboBrain 2.0's tuple lists, in absolute pixels of the *resized* input.

RoboBrain 2.0 is a Qwen2.5-VL fine-tune and inherits its absolute coordinates on the resized image
(``u_px = x * W / resized_W``). It answers points and trajectories as ``[(x, y), ...]`` (even when its
own trajectory template asks for ``[[x, y], ...]``) and grounding/affordance as ``[x1, y1, x2, y2]``,
after a long reasoning block that repeats the same coordinates in prose (ignored here).
"""

from __future__ import annotations

from .conventions import CoordinateConvention
from .grounding import TupleListGroundingFormat


class RoboBrain20Format(TupleListGroundingFormat):
    name = "robobrain2.0"
    convention = CoordinateConvention.ABSOLUTE_RESIZED

    def instruction(self, num_views: int | None = None) -> str:
        return (
            "Answer with a list of tuples [(x, y)] where x and y are integer pixel coordinates in the "
            "image (x from the left edge, y from the top edge)."
        )

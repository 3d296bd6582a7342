"""Labels computed from the simulator, never from a model: pure functions of arrays and scene
metadata (no rendering, no I/O), so each is testable on hand-made inputs.

- ``view``: per-view score (visible fraction x size x path) and the best view.
- ``affordance``: the pick pixel (deep inside the target's silhouette) and the place pixel (on the
  receptacle's top surface, inside a margin, clear of other things, satisfying the relation).
- ``relations``: the geometry of "in front of / behind / left of / right of the <anchor>" and of
  "the <corner> corner, as seen from <viewpoint>", in the receptacle's surface frame.
- ``base_pose``: the feasible set of base poses around a target and the labelled one.

What "right" means is in ../../shared/DESIGN.md ("Labels"); the definitions used here are in each
module's docstring. A label that cannot be satisfied raises ``LabelError``; the scene is rejected.
"""

from .errors import LabelError

__all__ = ["LabelError"]

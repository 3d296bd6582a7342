"""The view-selection label: which of the K views best shows the target *and* leads to a pose.

Per view ``k`` (DESIGN "Labels", view):

- ``visible_fraction_k = visible_pixels_k / unoccluded_pixels_k`` (capped at 1). ``visible_pixels``
  are the target's pixels in that view's segmentation. ``unoccluded_pixels`` is how many it would
  cover with nothing in front of it *and* no image border: for an object, a segmentation render of
  the target alone through a camera with the same focal length and a frame twice as wide and tall,
  at half resolution (counts x 4); for a receptacle's top surface, the area of its projected
  rectangle. So occlusion by chairs and clutter and being cut by the border both lower it.
- ``size_k = min(1, visible_pixels_k / (min_area_fraction * image area))``: a sliver far away is not
  "large enough to point at a precise spot".
- ``path_k``: 0 when no feasible base pose (``base_pose.feasible_base_poses``) is reachable from
  the view's base pose by a collision-free path for the robot's radius; otherwise
  ``min(1, (straight_k + slack) / path_length_k)``, where ``path_length_k`` is the shortest path to
  the nearest feasible pose and ``straight_k`` the straight-line distance to the nearest feasible
  pose: a view from which the way is blocked (a detour around a chair) scores lower. Feasible here
  means for the target's reference point (object centre, surface centre), since the affordance
  pixel is only chosen in the best view.
- ``score_k = visible_fraction_k * size_k * path_k``; the best view is the highest score (ties go to
  the most recent view). No view reaching ``min_score`` rejects the episode.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import LabelError


@dataclass(frozen=True)
class ViewEvidence:
    """What the simulator measured for one view (pixels of the stored image, metres)."""

    visible_pixels: int
    unoccluded_pixels: float
    image_pixels: int
    path_length: float = math.inf
    straight_distance: float = math.inf


@dataclass(frozen=True)
class ViewLabelConfig:
    min_area_fraction: float = 0.002  # of the image: 614 px on 480 x 640, ~25 x 25 px
    path_slack: float = 0.5  # m of detour that costs nothing
    min_score: float = 0.2


@dataclass(frozen=True)
class ViewLabel:
    """The label of one episode's view selection; tuples have one entry per view, oldest first."""

    best_view: int
    scores: tuple[float, ...]
    visible_fraction: tuple[float, ...]
    visible_pixels: tuple[int, ...]
    size_factor: tuple[float, ...]
    path_factor: tuple[float, ...]
    reachable: tuple[bool, ...]
    path_length: tuple[float | None, ...]

    def to_dict(self) -> dict:
        return {
            "best_view": self.best_view,
            "scores": list(self.scores),
            "visible_fraction": list(self.visible_fraction),
            "visible_pixels": list(self.visible_pixels),
            "size_factor": list(self.size_factor),
            "path_factor": list(self.path_factor),
            "reachable": list(self.reachable),
            "path_length": list(self.path_length),
        }


def _round(value: float) -> float:
    return round(float(value), 4)


def view_label(evidence: Sequence[ViewEvidence], cfg: ViewLabelConfig = ViewLabelConfig()) -> ViewLabel:
    """Score every view as the module docstring defines; raises ``LabelError("no_visible_view")``."""
    if not evidence:
        raise ValueError("view_label needs at least one view")
    fractions, sizes, paths, scores = [], [], [], []
    for e in evidence:
        fraction = min(1.0, e.visible_pixels / e.unoccluded_pixels) if e.unoccluded_pixels > 0 else 0.0
        size = min(1.0, e.visible_pixels / max(1.0, cfg.min_area_fraction * e.image_pixels))
        if math.isfinite(e.path_length):
            path = min(1.0, (e.straight_distance + cfg.path_slack) / max(e.path_length, 1e-9))
        else:
            path = 0.0
        fractions.append(_round(fraction))
        sizes.append(_round(size))
        paths.append(_round(path))
        scores.append(_round(fraction * size * path))
    best = max(range(len(scores)), key=lambda k: (scores[k], k))
    if scores[best] < cfg.min_score:
        raise LabelError(
            "no_visible_view", f"best view score {scores[best]:.3f} < {cfg.min_score} (scores {scores})"
        )
    return ViewLabel(
        best_view=best,
        scores=tuple(scores),
        visible_fraction=tuple(fractions),
        visible_pixels=tuple(int(e.visible_pixels) for e in evidence),
        size_factor=tuple(sizes),
        path_factor=tuple(paths),
        reachable=tuple(math.isfinite(e.path_length) for e in evidence),
        path_length=tuple(_round(e.path_length) if math.isfinite(e.path_length) else None for e in evidence),
    )


def projected_area(
    corners_world: np.ndarray, T_world_cam: np.ndarray, intrinsics, near: float = 0.05
) -> float:
    """Image area (pixels, unbounded image) of a planar convex polygon (N x 3 world corners, m, in
    order), clipped to the part at least ``near`` m in front of the camera: the unoccluded pixel
    count of a receptacle's top rectangle."""
    T = np.linalg.inv(np.asarray(T_world_cam, dtype=np.float64))
    cam = np.asarray(corners_world, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]
    clipped = []
    for a, b in zip(cam, np.roll(cam, -1, axis=0)):  # Sutherland-Hodgman against z >= near
        if a[2] >= near:
            clipped.append(a)
        if (a[2] >= near) != (b[2] >= near):
            t = (near - a[2]) / (b[2] - a[2])
            clipped.append(a + t * (b - a))
    if len(clipped) < 3:
        return 0.0
    p = np.asarray(clipped)
    u = intrinsics.fx * p[:, 0] / p[:, 2] + intrinsics.cx
    v = intrinsics.fy * p[:, 1] / p[:, 2] + intrinsics.cy
    return float(0.5 * abs(np.dot(u, np.roll(v, -1)) - np.dot(v, np.roll(u, -1))))

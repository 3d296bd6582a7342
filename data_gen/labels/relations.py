"""Spatial relations of a placement instruction, as regions of a receptacle's top surface.

Frames. World xy in metres. The *surface frame* is the receptacle's top rectangle
(``Surface.rect``): origin at its centre, axes ``x_s = (cos yaw, sin yaw)`` and ``y_s`` 90 deg CCW
from it, half sizes ``(hx, hy)``. Every relation is evaluated in a *viewer frame* whose two axes
are surface axes (so its regions are rectangles aligned with the surface's edges):

- ``front`` (unit): the direction the reference faces. For an anchor with a face (monitor,
  laptop: its body -y, the screen side) it is that face; for a round anchor (lamp, plant, plate)
  and for corner instructions seen "from where you stand" it points from the reference towards the
  robot's camera in the labelled view (the egocentric reading). Either way it is snapped to the
  nearest of ``+-x_s, +-y_s``.
- ``left`` = ``front`` turned 90 deg clockwise: the left hand of a viewer who stands on the
  ``front`` side and looks back at the reference (along ``-front``).

With ``s_f = (p - a) . front``, ``s_l = (p - a) . left`` for a point ``p`` and the anchor centre
``a``, the anchor's half extents ``e_f, e_l`` along those axes, ``gap`` and ``band`` (metres):

- ``in_front_of``: ``e_f + gap <= s_f <= e_f + gap + band`` and ``|s_l| <= e_l + slack``
- ``behind``: the same with ``-s_f``
- ``left_of``: ``e_l + gap <= s_l <= e_l + gap + band`` and ``|s_f| <= e_f + slack``
- ``right_of``: the same with ``-s_l``
- ``corner`` (``bottom-left`` etc.): with ``t_f, t_l`` measured from the *surface* centre and the
  surface half sizes ``H_f, H_l`` along ``front, left`` shrunk by the edge margin to ``h_f, h_l``:
  "bottom" is the side nearest the viewer, ``t_f >= h_f / 2``; "top" ``t_f <= -h_f / 2``;
  "left" ``t_l >= h_l / 2``; "right" ``t_l <= -h_l / 2``. So a corner is the outer quarter of each
  axis, a sixteenth of the usable surface, at that corner.
- ``on``: anywhere on the surface (the plain instruction).

Whether a point is on the surface at all, inside the edge margin and clear of other things, is
checked by the place labeller, not here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

KINDS = ("on", "in_front_of", "behind", "left_of", "right_of", "corner")
CORNERS = ("bottom-left", "bottom-right", "top-left", "top-right")
FACED_ANCHORS = ("monitor", "laptop")  # anchors whose body -y is a face people call their front
_WORDS = {
    "in_front_of": "in front of",
    "behind": "behind",
    "left_of": "to the left of",
    "right_of": "to the right of",
}


def surface_axes(yaw: float) -> np.ndarray:
    """The four unit directions ``+x_s, +y_s, -x_s, -y_s`` of a surface of ``yaw`` rad (4 x 2, world)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, s], [-s, c], [-c, -s], [s, -c]])


def snap_to_surface_axis(direction, yaw: float) -> np.ndarray:
    """The surface axis (unit, world xy) closest in angle to ``direction`` (any non-zero 2-vector)."""
    d = np.asarray(direction, dtype=np.float64).reshape(2)
    if not np.hypot(*d) > 1e-9:
        raise ValueError(f"snap_to_surface_axis: direction {d.tolist()} has no angle")
    axes = surface_axes(yaw)
    return axes[int(np.argmax(axes @ d))]


def left_of_front(front) -> np.ndarray:
    """The viewer's left for a viewer on the ``front`` side looking along ``-front``: ``front``
    turned 90 deg clockwise, ``(f_y, -f_x)``."""
    f = np.asarray(front, dtype=np.float64)
    return np.array([f[1], -f[0]])


def extent_along(half_size, yaw: float, axis) -> float:
    """Half extent (m) of a rectangle with ``half_size`` and ``yaw`` along unit ``axis``."""
    a = np.asarray(axis, dtype=np.float64)
    c, s = math.cos(yaw), math.sin(yaw)
    return float(half_size[0] * abs(a @ (c, s)) + half_size[1] * abs(a @ (-s, c)))


def anchor_front(category: str, anchor_yaw: float, anchor_xy, camera_xy, surface_yaw: float):
    """``(front, source)``: the snapped front of an anchor and where it came from (``"face"`` for
    monitors and laptops, whose body -y is their face; ``"viewer"`` for round anchors, pointing to
    the camera)."""
    if category in FACED_ANCHORS:
        direction = np.array([math.sin(anchor_yaw), -math.cos(anchor_yaw)])  # body -y in world
        return snap_to_surface_axis(direction, surface_yaw), "face"
    direction = np.asarray(camera_xy, dtype=np.float64) - np.asarray(anchor_xy, dtype=np.float64)
    return snap_to_surface_axis(direction, surface_yaw), "viewer"


@dataclass(frozen=True)
class PlacementRelation:
    """One instruction's relation, resolved to geometry (see the module docstring for the regions).

    ``surface_centre``/``surface_half``/``surface_yaw``: the receptacle's top (m, rad);
    ``front``: the snapped viewer-frame axis; ``anchor_*``: the anchor's name, words, centre (m) and
    its half extents along ``front``/``left`` (m), for anchor relations; ``corner`` for corners;
    ``viewpoint``: ``"anchor"`` (imagine facing it) or ``"viewer"`` (as seen from the robot).
    """

    kind: str
    surface_centre: tuple[float, float]
    surface_half: tuple[float, float]
    surface_yaw: float
    front: tuple[float, float]
    margin: float
    anchor: str | None = None
    anchor_words: str | None = None
    anchor_xy: tuple[float, float] | None = None
    anchor_extent: tuple[float, float] | None = None
    corner: str | None = None
    viewpoint: str | None = None
    gap: float = 0.03
    band: float = 0.25
    slack: float = 0.05

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"PlacementRelation.kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind == "corner" and self.corner not in CORNERS:
            raise ValueError(f"PlacementRelation.corner must be one of {CORNERS}, got {self.corner!r}")
        if self.kind in _WORDS and (self.anchor_xy is None or self.anchor_extent is None):
            raise ValueError(f"PlacementRelation {self.kind!r} needs an anchor position and extent")

    @property
    def left(self) -> np.ndarray:
        return left_of_front(self.front)

    def holds(self, points_xy) -> np.ndarray:
        """Boolean per world point (N x 2, m): inside the relation's region."""
        p = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        f, lft = np.asarray(self.front), self.left
        if self.kind == "on":
            return np.ones(len(p), dtype=bool)
        if self.kind == "corner":
            d = p - np.asarray(self.surface_centre)
            h_f = extent_along(self.surface_half, self.surface_yaw, f) - self.margin
            h_l = extent_along(self.surface_half, self.surface_yaw, lft) - self.margin
            t_f, t_l = d @ f, d @ lft
            vertical, horizontal = self.corner.split("-")
            ok_f = t_f >= h_f / 2 if vertical == "bottom" else t_f <= -h_f / 2
            ok_l = t_l >= h_l / 2 if horizontal == "left" else t_l <= -h_l / 2
            return ok_f & ok_l
        d = p - np.asarray(self.anchor_xy)
        s_f, s_l = d @ f, d @ lft
        e_f, e_l = self.anchor_extent
        near, far = self.gap, self.gap + self.band
        if self.kind in ("in_front_of", "behind"):
            along = s_f if self.kind == "in_front_of" else -s_f
            return (along >= e_f + near) & (along <= e_f + far) & (np.abs(s_l) <= e_l + self.slack)
        across = s_l if self.kind == "left_of" else -s_l
        return (across >= e_l + near) & (across <= e_l + far) & (np.abs(s_f) <= e_f + self.slack)

    def instruction(self, object_words: str, receptacle_words: str) -> str:
        """The instruction sentence a user would give for this relation."""
        base = f"place the {object_words} on the {receptacle_words}"
        if self.kind == "on":
            return base
        if self.kind in _WORDS:
            return f"{base}, {_WORDS[self.kind]} the {self.anchor_words}"
        where = f"place the {object_words} at the {self.corner} corner of the {receptacle_words}"
        if self.viewpoint == "anchor":
            return f"imagine facing the {self.anchor_words}, {where}"
        return f"as seen from where you stand, {where}"

    def to_dict(self) -> dict:
        import dataclasses

        out = dataclasses.asdict(self)
        out["left"] = [float(v) for v in self.left]
        return out


def relation_for(
    kind: str,
    surface,
    margin: float,
    camera_xy,
    anchor=None,
    corner: str | None = None,
) -> PlacementRelation:
    """Resolve a relation on ``surface`` (a ``scenes.Surface``) for a camera at ``camera_xy`` (world m)
    and an optional ``anchor`` (a ``scenes.Entity`` on that surface): picks ``front`` as the module
    docstring says (a corner with an anchor is "imagine facing the anchor": its front)."""
    common = {
        "surface_centre": tuple(float(v) for v in surface.rect.centre),
        "surface_half": tuple(float(v) for v in surface.half_size),
        "surface_yaw": float(surface.yaw),
        "margin": float(margin),
        "corner": corner,
    }
    if anchor is None:
        if kind in _WORDS:
            raise ValueError(f"relation {kind!r} needs an anchor")
        front = snap_to_surface_axis(np.asarray(camera_xy) - np.asarray(surface.rect.centre), surface.yaw)
        viewpoint = "viewer" if kind == "corner" else None
        return PlacementRelation(kind, front=tuple(float(v) for v in front), viewpoint=viewpoint, **common)
    front, _ = anchor_front(anchor.category, anchor.yaw, anchor.position[:2], camera_xy, surface.yaw)
    footprint = anchor.footprint
    half, yaw = (
        (footprint.half_size, footprint.yaw)
        if footprint is not None
        else (anchor.half_extents[:2], anchor.yaw)
    )
    extent = (extent_along(half, yaw, front), extent_along(half, yaw, left_of_front(front)))
    return PlacementRelation(
        kind,
        front=tuple(float(v) for v in front),
        anchor=anchor.name,
        anchor_words=anchor.display_name,
        anchor_xy=tuple(float(v) for v in anchor.position[:2]),
        anchor_extent=tuple(float(v) for v in extent),
        viewpoint="anchor" if kind == "corner" else None,
        **common,
    )

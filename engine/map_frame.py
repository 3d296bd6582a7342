"""The top-down map's geometry: which world region it shows, metres to pixels, the scale bar's
length, and where a goal off the map meets the map's border. Pure functions, no drawing.

Why the region is fixed by the views and the target, not by everything drawn: a goal the model put
20 m away used to stretch the map until views, target and footprint were dots (or, off a fixed map,
vanished). The map shows where the robot stood (``MIN_PADDING_M`` around each view) and the target
with the arm's reach and the footprint around it, so every goal from which the arm could reach the
target is on it; a goal beyond that is drawn as an arrow at the border with its distance
(``border_point``).

Frames and units: world ``(x, y)`` in metres (the episode's world frame); map pixels ``(column,
row)`` with row 0 at the top, so world +x is right and world +y is up.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

MIN_PADDING_M = 0.5  # metres of map around each view's base and the target, at least
ROUND_LENGTHS_M = (0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 2.5, 5.0, 10.0, 20.0, 25.0, 50.0, 100.0)
SCALE_BAR_SHARE = 0.3  # the scale bar is the longest round length up to this share of the map's width


@dataclass(frozen=True)
class MapFrame:
    """A world rectangle ``[x_min, x_min + width_px / px_per_m] x [y_max - height_px / px_per_m, y_max]``
    shown on a ``width_px`` x ``height_px`` image at ``px_per_m`` pixels per metre (same on both axes)."""

    x_min: float
    y_max: float
    px_per_m: float
    width_px: int
    height_px: int

    @property
    def x_max(self) -> float:
        return self.x_min + self.width_px / self.px_per_m

    @property
    def y_min(self) -> float:
        return self.y_max - self.height_px / self.px_per_m

    def to_pixel(self, x: float, y: float) -> tuple[float, float]:
        """World ``(x, y)`` metres to continuous map pixel ``(column, row)``; pixel centres at ``i + 0.5``."""
        return (x - self.x_min) * self.px_per_m, (self.y_max - y) * self.px_per_m

    def contains(self, x: float, y: float) -> bool:
        """Whether world ``(x, y)`` lies on the map (inside its outermost pixels)."""
        column, row = self.to_pixel(x, y)
        return 0.0 <= column < self.width_px and 0.0 <= row < self.height_px


def map_frame_for(regions: Iterable[tuple[float, float, float]], width_px: int, height_px: int) -> MapFrame:
    """The frame showing every world disc ``(x, y, radius_m)`` of ``regions`` (a radius below
    ``MIN_PADDING_M`` counts as that), centred, at the largest scale that fits ``width_px`` x ``height_px``."""
    boxes = [(x, y, max(MIN_PADDING_M, r)) for x, y, r in regions] or [(0.0, 0.0, MIN_PADDING_M)]
    x_lo, x_hi = min(x - r for x, _, r in boxes), max(x + r for x, _, r in boxes)
    y_lo, y_hi = min(y - r for _, y, r in boxes), max(y + r for _, y, r in boxes)
    px_per_m = min(width_px / (x_hi - x_lo), height_px / (y_hi - y_lo))
    return MapFrame(
        x_min=(x_lo + x_hi) / 2 - width_px / px_per_m / 2,
        y_max=(y_lo + y_hi) / 2 + height_px / px_per_m / 2,
        px_per_m=px_per_m,
        width_px=width_px,
        height_px=height_px,
    )


def scale_bar_length_m(frame: MapFrame, share: float = SCALE_BAR_SHARE) -> float:
    """The longest of ``ROUND_LENGTHS_M`` (metres) no longer than ``share`` of the map's width."""
    limit = share * frame.width_px / frame.px_per_m
    fitting = [length for length in ROUND_LENGTHS_M if length <= limit]
    return fitting[-1] if fitting else ROUND_LENGTHS_M[0]


def metres_label(length_m: float) -> str:
    """``0.5 m``, ``1 m``, ``2.5 m``, ``5 cm``: a round length as a reader writes it."""
    if length_m < 0.1:
        return f"{length_m * 100:g} cm"
    return f"{length_m:g} m"


def border_point(
    frame: MapFrame, inside: tuple[float, float], outside: tuple[float, float]
) -> tuple[int, int]:
    """The border pixel ``(column, row)`` where the segment from world point ``inside`` (on the map)
    towards world point ``outside`` (off it) leaves the map.

    The segment is followed in continuous pixels until it crosses the map's outermost pixel centres;
    the result lies on column 0 or ``width_px - 1``, or row 0 or ``height_px - 1``, exactly."""
    c0, r0 = frame.to_pixel(*inside)
    c1, r1 = frame.to_pixel(*outside)
    lo_c, hi_c, lo_r, hi_r = 0.5, frame.width_px - 0.5, 0.5, frame.height_px - 0.5
    dc, dr = c1 - c0, r1 - r0
    exits = []  # (t, the border this crossing is on)
    if dc > 0:
        exits.append(((hi_c - c0) / dc, "right"))
    elif dc < 0:
        exits.append(((lo_c - c0) / dc, "left"))
    if dr > 0:
        exits.append(((hi_r - r0) / dr, "bottom"))
    elif dr < 0:
        exits.append(((lo_r - r0) / dr, "top"))
    if not exits:
        raise ValueError(f"border_point: the two points coincide at {inside}")
    t, side = min(exits)
    t = max(0.0, t)
    column = min(frame.width_px - 1, max(0, math.floor(c0 + t * dc)))
    row = min(frame.height_px - 1, max(0, math.floor(r0 + t * dr)))
    if side == "right":
        column = frame.width_px - 1
    elif side == "left":
        column = 0
    elif side == "bottom":
        row = frame.height_px - 1
    else:
        row = 0
    return column, row

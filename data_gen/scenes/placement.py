"""The output of structure randomisation: a list of placements, each a shape and where its body frame
goes. Shared by the floor planner (``layout``) and the surface planner (``tabletop``) and consumed by
the spec builder; pure data, no MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .catalog import ObjectKind
from .parts import Shape
from .types import Rect2D, RoomInfo, Surface

DROP = 0.002  # m above the support that movable things start at; settling removes it


@dataclass(frozen=True)
class Placement:
    """One thing to build. ``position`` is the body frame in world (m): on the floor under the footprint
    centre for receptacles and obstacles, at the bounding-box centre for movable things; ``yaw`` rad."""

    name: str
    role: str
    category: str
    colour: str
    shape: Shape
    position: tuple[float, float, float]
    yaw: float
    footprint: Rect2D
    support: str | None = None
    surface: Surface | None = None
    density: float = 0.0
    rolls: bool = False
    against_wall: bool = False


@dataclass(frozen=True)
class Layout:
    room: RoomInfo
    placements: tuple[Placement, ...]


def rot2(yaw: float) -> np.ndarray:
    """2x2 rotation by ``yaw`` rad (counter-clockwise)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


class Namer:
    """Unique, readable names: "red_mug", then "red_mug_2"."""

    def __init__(self) -> None:
        self.seen: dict[str, int] = {}

    def __call__(self, base: str) -> str:
        self.seen[base] = self.seen.get(base, 0) + 1
        return base if self.seen[base] == 1 else f"{base}_{self.seen[base]}"


def movable(
    name: str,
    role: str,
    kind: ObjectKind,
    colour: str,
    shape: Shape,
    xy,
    z_support: float,
    yaw: float,
    support: str,
) -> Placement:
    """A free body standing on a support whose top is at ``z_support`` m, ``DROP`` above it."""
    hx, hy, hz = shape.half_extents
    footprint = Rect2D((float(xy[0]), float(xy[1])), (hx, hy), float(yaw))
    return Placement(
        name,
        role,
        kind.category,
        colour,
        shape,
        (float(xy[0]), float(xy[1]), z_support + hz + DROP),
        float(yaw),
        footprint,
        support=support,
        density=kind.density,
        rolls=kind.rolls,
    )

"""Surface planning: anchors and objects on receptacle tops, without overlap.

Each thing is reduced to its bounding circle (radius = half diagonal of its box), so any yaw, now or
after the state hook's jitter, stays inside the surface and clear of its neighbours. Anchors go
first (they are big); on receptacles against a wall they stand in the back half and face the front,
so "in front of the monitor" means the open side of the desk. Some objects are "twins" (a second
mug in another colour), so instructions must name the colour.
"""

from __future__ import annotations

import numpy as np

from .catalog import RECEPTACLES, ObjectKind, anchors_for, objects_for
from .families import FamilyConfig
from .placement import Namer, Placement, movable, rot2

Rng = np.random.Generator
EDGE = 0.02  # m kept free along surface edges
GAP = 0.01  # m between the bounding circles of neighbours
ANCHOR_TURN = 0.2  # rad: front-facing anchors deviate at most this much from the receptacle's yaw


def _spot(
    rng: Rng,
    half: tuple[float, float],
    radius: float,
    taken: list[tuple[np.ndarray, float]],
    back_half: bool,
    extent: tuple[float, float] | None = None,
) -> np.ndarray | None:
    """A free point (surface-local, m) for a thing of bounding-circle ``radius``, or None after a bounded
    search. ``extent`` (surface-frame half sizes) replaces the circle for the edge test of things whose
    yaw is nearly fixed (front-facing anchors)."""
    ex, ey = extent if extent is not None else (radius, radius)
    sx, sy = half[0] - ex - EDGE, half[1] - ey - EDGE
    if sx < 0 or sy < 0:
        return None
    y_low = min(0.0, sy) if back_half else -sy
    for _ in range(30):
        point = np.array([rng.uniform(-sx, sx), rng.uniform(y_low, sy)])
        if all(np.linalg.norm(point - p) >= radius + r + GAP for p, r in taken):
            return point
    return None


def _pick_object(
    cfg: FamilyConfig, rng: Rng, kinds: tuple[ObjectKind, ...], used: dict[str, set[str]]
) -> tuple[ObjectKind, str]:
    """A category and colour; with ``twin_probability`` an already used category in a new colour."""
    if used and rng.random() < cfg.twin_probability:
        twins = [k for k in kinds if k.category in used and set(k.colours) - used[k.category]]
        if twins:
            kind = twins[int(rng.integers(len(twins)))]
            fresh = sorted(set(kind.colours) - used[kind.category])
            return kind, str(rng.choice(fresh))
    kind = kinds[int(rng.integers(len(kinds)))]
    return kind, str(rng.choice(kind.colours))


def _facing_extent(half_extents, turn: float) -> tuple[float, float]:
    """Surface-frame half sizes of a box turned by up to ``turn`` rad about z."""
    hx, hy = half_extents[0], half_extents[1]
    c, s = np.cos(turn), np.sin(turn)
    return (hx * c + hy * s, hx * s + hy * c)


class _Top:
    """The free space left on one receptacle's top while it is being filled."""

    def __init__(self, rng: Rng, receptacle: Placement, namer: Namer) -> None:
        assert receptacle.surface is not None, f"receptacle {receptacle.name} has no surface"
        self.rng, self.receptacle, self.surface, self.namer = rng, receptacle, receptacle.surface, namer
        self.taken: list[tuple[np.ndarray, float]] = []

    def put(self, kind: ObjectKind, colour: str, role: str) -> Placement | None:
        """Build one thing and find it a spot; None (and nothing reserved) if it does not fit."""
        rng, surface = self.rng, self.surface
        shape = kind.build(rng, colour)
        facing = role == "anchor" and self.receptacle.against_wall
        extent = _facing_extent(shape.half_extents, ANCHOR_TURN + 0.15) if facing else None
        point = _spot(rng, surface.half_size, shape.radius_xy, self.taken, back_half=facing, extent=extent)
        if point is None:
            return None
        self.taken.append((point, shape.radius_xy))
        xy = np.asarray(surface.rect.centre) + rot2(surface.yaw) @ point
        if facing:
            yaw = surface.yaw + rng.uniform(-ANCHOR_TURN, ANCHOR_TURN)
        else:
            yaw = rng.uniform(-np.pi, np.pi)
        name = self.namer(f"{colour}_{kind.category}")
        return movable(name, role, kind, colour, shape, xy, surface.height, float(yaw), self.receptacle.name)


def place_on_surfaces(
    cfg: FamilyConfig, rng: Rng, receptacles: list[Placement], namer: Namer
) -> list[Placement]:
    """Anchors and objects on every receptacle; each receptacle gets at least one object if one fits
    (an anchor that leaves no room for any object is dropped)."""
    kinds = objects_for(cfg.rooms)
    used: dict[str, set[str]] = {}
    placed: list[Placement] = []

    def fill(top: _Top, count: int) -> list[Placement]:
        here = []
        for _ in range(count):
            for _attempt in range(3):  # a big category may not fit a small top: try another one
                kind, colour = _pick_object(cfg, rng, kinds, used)
                item = top.put(kind, colour, "object")
                if item is not None:
                    used.setdefault(kind.category, set()).add(colour)
                    here.append(item)
                    break
        return here

    for receptacle in receptacles:
        top = _Top(rng, receptacle, namer)
        anchor = None
        anchor_kinds = anchors_for(cfg.rooms, RECEPTACLES[receptacle.category].anchors)
        if anchor_kinds and rng.random() < cfg.anchor_probability:
            kind = anchor_kinds[int(rng.integers(len(anchor_kinds)))]
            anchor = top.put(kind, str(rng.choice(kind.colours)), "anchor")

        half = top.surface.half_size
        most = int(np.clip(4 * half[0] * half[1] / 0.05, 1, cfg.objects_per_surface[1]))
        count = int(rng.integers(min(cfg.objects_per_surface[0], most), most + 1))
        here = fill(top, count)
        if anchor is not None and not here:
            top.taken.clear()
            anchor = None
            here = fill(top, max(1, count))
        placed.extend(([anchor] if anchor is not None else []) + here)
    if not any(p.role == "object" for p in placed):
        raise RuntimeError(f"tabletop: no object fits on {[r.name for r in receptacles]}")
    return placed

"""Primitive parts and the colour palette that every scene thing is assembled from.

A ``Part`` is one MuJoCo primitive in its owner's body frame; a ``Shape`` is a list of parts plus
the bounding box they fill. Shapes are pure data so that layout (which only needs bounding boxes)
and the spec builder (which turns parts into geoms) share one description, and shape code can be
tested without MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Named colours (linear-ish RGB in 0..1). Names are what prompts and labels say ("the red mug").
PALETTE: dict[str, tuple[float, float, float]] = {
    "red": (0.78, 0.12, 0.12),
    "orange": (0.95, 0.50, 0.08),
    "yellow": (0.95, 0.85, 0.15),
    "green": (0.20, 0.62, 0.22),
    "blue": (0.15, 0.35, 0.80),
    "navy": (0.10, 0.14, 0.38),
    "purple": (0.50, 0.22, 0.62),
    "pink": (0.95, 0.55, 0.70),
    "white": (0.93, 0.93, 0.91),
    "black": (0.08, 0.08, 0.09),
    "grey": (0.50, 0.50, 0.52),
    "silver": (0.75, 0.76, 0.78),
    "gold": (0.83, 0.68, 0.22),
    "brown": (0.45, 0.28, 0.14),
    "beige": (0.86, 0.78, 0.62),
    "teal": (0.10, 0.55, 0.55),
    "clear": (0.75, 0.88, 0.95),
    # Furniture and room finishes.
    "oak": (0.66, 0.48, 0.30),
    "walnut": (0.36, 0.23, 0.14),
    "birch": (0.85, 0.74, 0.56),
    "cream": (0.94, 0.91, 0.83),
    "charcoal": (0.22, 0.22, 0.24),
    "sage": (0.62, 0.70, 0.58),
    "sky": (0.70, 0.80, 0.90),
    "terracotta": (0.72, 0.38, 0.24),
}

# Colours rendered see-through; everything else is opaque.
TRANSLUCENT = {"clear": 0.5}

BOX, CYLINDER, SPHERE, CAPSULE, ELLIPSOID = "box", "cylinder", "sphere", "capsule", "ellipsoid"


def rgba(colour: str, shade: float = 1.0) -> tuple[float, float, float, float]:
    """RGBA of a palette colour, optionally darkened/brightened by ``shade`` (1 = as named)."""
    if colour not in PALETTE:
        raise KeyError(f"unknown colour {colour!r}; palette has {', '.join(sorted(PALETTE))}")
    r, g, b = (float(np.clip(c * shade, 0.0, 1.0)) for c in PALETTE[colour])
    return (r, g, b, TRANSLUCENT.get(colour, 1.0))


@dataclass(frozen=True)
class Part:
    """One primitive: ``kind`` in box/cylinder/sphere/capsule/ellipsoid, MuJoCo ``size`` (half sizes,
    radius + half length, ...) in m, ``pos`` (m) and ``quat`` (w, x, y, z) in the owner's body frame.
    ``collide=False`` parts are decoration only: no contacts, no mass."""

    name: str
    kind: str
    size: tuple[float, ...]
    pos: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    collide: bool = True
    density: float | None = None  # kg/m^3; None = the owner's density


@dataclass(frozen=True)
class Shape:
    """Parts of one thing and its axis-aligned bounding box half extents (m, body frame)."""

    parts: tuple[Part, ...]
    half_extents: tuple[float, float, float]

    @property
    def radius_xy(self) -> float:
        """Radius of the vertical cylinder that contains the shape at any yaw (m)."""
        return float(np.hypot(self.half_extents[0], self.half_extents[1]))


def quat_about(axis: str, angle: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) for a rotation of ``angle`` rad about body axis x, y or z."""
    half = 0.5 * angle
    vec = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}[axis]
    s = float(np.sin(half))
    return (float(np.cos(half)), vec[0] * s, vec[1] * s, vec[2] * s)


def box(name: str, half: tuple[float, float, float], pos, colour, shade=1.0, **kw) -> Part:
    return Part(name, BOX, tuple(float(h) for h in half), _vec3(pos), rgba(colour, shade), **kw)


def cylinder(name: str, radius: float, half_height: float, pos, colour, shade=1.0, **kw) -> Part:
    return Part(name, CYLINDER, (float(radius), float(half_height)), _vec3(pos), rgba(colour, shade), **kw)


def sphere(name: str, radius: float, pos, colour, shade=1.0, **kw) -> Part:
    return Part(name, SPHERE, (float(radius),), _vec3(pos), rgba(colour, shade), **kw)


def capsule(name: str, radius: float, half_length: float, pos, colour, shade=1.0, **kw) -> Part:
    return Part(name, CAPSULE, (float(radius), float(half_length)), _vec3(pos), rgba(colour, shade), **kw)


def ellipsoid(name: str, radii: tuple[float, float, float], pos, colour, shade=1.0, **kw) -> Part:
    return Part(name, ELLIPSOID, tuple(float(r) for r in radii), _vec3(pos), rgba(colour, shade), **kw)


def _vec3(pos) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in pos)
    return (x, y, z)


def quat_mul(a, b) -> tuple[float, float, float, float]:
    """Hamilton product a * b of (w, x, y, z) quaternions: rotate by b, then by a."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


def quat_to_matrix(q) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def part_half_extents(part: Part) -> np.ndarray:
    """Half extents (m) of the part's axis-aligned bounding box in the owner frame, about ``part.pos``."""
    R = quat_to_matrix(part.quat)
    if part.kind == BOX:
        return np.abs(R) @ np.asarray(part.size)
    if part.kind == SPHERE:
        return np.full(3, part.size[0])
    if part.kind == ELLIPSOID:
        return np.sqrt((R * np.asarray(part.size)) ** 2 @ np.ones(3))
    radius, half = part.size[0], part.size[1]
    axis = np.abs(R[:, 2])
    disc = radius * np.sqrt(np.clip(1.0 - axis**2, 0.0, 1.0))
    if part.kind == CYLINDER:
        return axis * half + disc
    if part.kind == CAPSULE:
        return axis * half + radius
    raise ValueError(f"Part {part.name!r}: unknown kind {part.kind!r}")


def make_shape(parts: list[Part]) -> Shape:
    """Shape from parts laid out in any frame: moves them so the body frame sits at the centre of their
    joint bounding box (what placement and labels call the object's centre)."""
    lo = np.min([np.asarray(p.pos) - part_half_extents(p) for p in parts], axis=0)
    hi = np.max([np.asarray(p.pos) + part_half_extents(p) for p in parts], axis=0)
    centre = 0.5 * (lo + hi)
    moved = tuple(
        Part(p.name, p.kind, p.size, _vec3(np.asarray(p.pos) - centre), p.rgba, p.quat, p.collide, p.density)
        for p in parts
    )
    return Shape(moved, _vec3(0.5 * (hi - lo)))


def floor_shape(parts: list[Part]) -> tuple[Shape, np.ndarray]:
    """Shape of a floor-standing thing laid out with z = 0 on the floor: recentres x, y only, so the body
    frame stays on the floor under the footprint centre. Returns the shape and the xy shift applied
    (subtract it from any other point given in the layout frame, e.g. a surface centre)."""
    lo = np.min([np.asarray(p.pos) - part_half_extents(p) for p in parts], axis=0)
    hi = np.max([np.asarray(p.pos) + part_half_extents(p) for p in parts], axis=0)
    if lo[2] < -1e-6:
        raise ValueError(f"floor shape reaches below the floor (z = {lo[2]:.4f} m); part layout is wrong")
    shift = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.0])
    moved = tuple(
        Part(p.name, p.kind, p.size, _vec3(np.asarray(p.pos) - shift), p.rgba, p.quat, p.collide, p.density)
        for p in parts
    )
    half = (0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1]), 0.5 * hi[2])
    return Shape(moved, _vec3(half)), shift[:2]

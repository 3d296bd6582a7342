"""Things on the floor: static obstacles that block approaches (chairs, stools, bins, plants, poufs)
and loose floor clutter (shoes, baskets, storage boxes) that is free to move.

Obstacles are laid out with z = 0 on the floor and keep their body frame there (``floor_shape``);
their "front" is body -y (a chair's sitter faces -y, so a chair placed at a table turns -y to it).
Floor clutter are ordinary objects (``make_shape``, body frame at the bounding-box centre).
"""

from __future__ import annotations

import numpy as np

from .parts import Shape, box, cylinder, ellipsoid, floor_shape, make_shape

Rng = np.random.Generator


def chair(rng: Rng, colour: str) -> Shape:
    hx, hy = rng.uniform(0.2, 0.23), rng.uniform(0.2, 0.23)
    seat, back = rng.uniform(0.43, 0.47), rng.uniform(0.82, 0.95)
    parts = [box("seat", (hx, hy, 0.02), (0, 0, seat - 0.02), colour)]
    for k, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        parts.append(
            box(
                f"leg{k}",
                (0.018, 0.018, (seat - 0.04) / 2),
                (sx * (hx - 0.02), sy * (hy - 0.02), (seat - 0.04) / 2),
                colour,
                0.8,
            )
        )
    parts.append(
        box("back", (hx, 0.015, (back - seat) / 2), (0, hy - 0.015, seat + (back - seat) / 2), colour, 0.9)
    )
    return floor_shape(parts)[0]


def stool(rng: Rng, colour: str) -> Shape:
    r, seat = rng.uniform(0.16, 0.2), float(rng.choice([0.45, 0.65]))
    return floor_shape(
        [
            cylinder("base", 0.85 * r, 0.012, (0, 0, 0.012), "charcoal"),
            cylinder("column", 0.025, (seat - 0.074) / 2, (0, 0, 0.024 + (seat - 0.074) / 2), "silver"),
            cylinder("seat", r, 0.025, (0, 0, seat - 0.025), colour),
        ]
    )[0]


def bin_(rng: Rng, colour: str) -> Shape:
    r, h = rng.uniform(0.12, 0.17), rng.uniform(0.3, 0.45)
    return floor_shape(
        [
            cylinder("body", r, h / 2, (0, 0, h / 2), colour),
            cylinder("rim", 1.04 * r, 0.012, (0, 0, h - 0.012), colour, 0.75),
            cylinder("inside", 0.92 * r, 0.0006, (0, 0, h - 0.0004), "black", collide=False),
        ]
    )[0]


def floor_plant(rng: Rng, colour: str) -> Shape:
    r, h = rng.uniform(0.14, 0.19), rng.uniform(0.28, 0.4)
    leaves = rng.uniform(0.25, 0.33)
    return floor_shape(
        [
            cylinder("pot", r, h / 2, (0, 0, h / 2), colour),
            cylinder("soil", 0.9 * r, 0.0006, (0, 0, h - 0.0004), "brown", 0.6, collide=False),
            ellipsoid("leaves", (leaves, leaves, 1.5 * leaves), (0, 0, h + 1.3 * leaves), "green", 0.75),
        ]
    )[0]


def pouf(rng: Rng, colour: str) -> Shape:
    r, h = rng.uniform(0.2, 0.26), rng.uniform(0.38, 0.45)
    return floor_shape(
        [
            cylinder("body", r, h / 2, (0, 0, h / 2), colour),
            cylinder("top", 0.95 * r, 0.0006, (0, 0, h + 0.0002), colour, 0.85, collide=False),
        ]
    )[0]


def shoe(rng: Rng, colour: str) -> Shape:
    length = rng.uniform(0.12, 0.15)
    return make_shape(
        [
            box("sole", (length, 0.045, 0.012), (0, 0, 0.012), "charcoal" if colour != "black" else "white"),
            ellipsoid("upper", (0.9 * length, 0.042, 0.045), (-0.1 * length, 0, 0.047), colour),
        ]
    )


def basket(rng: Rng, colour: str) -> Shape:
    r, h = rng.uniform(0.14, 0.2), rng.uniform(0.15, 0.25)
    return make_shape(
        [
            cylinder("body", r, h / 2, (0, 0, h / 2), colour),
            cylinder("rim", 1.03 * r, 0.01, (0, 0, h - 0.01), colour, 0.75),
            cylinder("inside", 0.9 * r, 0.0006, (0, 0, h - 0.0004), colour, 0.5, collide=False),
        ]
    )


def storage_box(rng: Rng, colour: str) -> Shape:
    hx, hy, hz = rng.uniform(0.15, 0.25), rng.uniform(0.12, 0.2), rng.uniform(0.1, 0.18)
    return make_shape(
        [
            box("body", (hx, hy, hz), (0, 0, hz), colour),
            box("lid", (hx + 0.006, hy + 0.006, 0.012), (0, 0, 2 * hz - 0.006), colour, 0.8),
        ]
    )

"""Receptacles: furniture with a flat top surface built from boxes, at real heights (table 0.75 m,
counter 0.9, desk 0.75, coffee table 0.45, shelf 0.8-1.2, cabinet 0.75-0.9, nightstand 0.55,
sofa seat 0.45, bed 0.5).

Each builder lays its parts out in a body frame on the floor: x along the width, y along the depth,
the back (the wall side, for things that stand against a wall) at +y and the front at -y. It returns
the floor-framed shape and the top surface as a rectangle in that body frame plus its height (m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .parts import Part, Shape, box, cylinder, floor_shape
from .types import Rect2D

Rng = np.random.Generator


@dataclass(frozen=True)
class Furniture:
    """A receptacle's parts (body frame on the floor), top surface (body-frame rectangle, yaw 0) and
    whether its back belongs against a wall."""

    shape: Shape
    surface: Rect2D
    surface_height: float
    against_wall: bool


def _finish(parts: list[Part], surface_xy, surface_half, height: float, against_wall: bool) -> Furniture:
    shape, shift = floor_shape(parts)
    centre = (float(surface_xy[0] - shift[0]), float(surface_xy[1] - shift[1]))
    return Furniture(
        shape, Rect2D(centre, (float(surface_half[0]), float(surface_half[1])), 0.0), height, against_wall
    )


def _legs(hx, hy, height, inset, half_width, colour, shade=0.85) -> list[Part]:
    return [
        box(
            f"leg{k}",
            (half_width, half_width, height / 2),
            (sx * (hx - inset), sy * (hy - inset), height / 2),
            colour,
            shade,
        )
        for k, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1)))
    ]


def _table_like(hx, hy, height, top, colour) -> list[Part]:
    return [box("top", (hx, hy, top), (0, 0, height - top), colour)] + _legs(
        hx, hy, height - 2 * top, 0.05, 0.022, colour
    )


def table(rng: Rng, colour: str) -> Furniture:
    hx, hy, height = rng.uniform(0.45, 0.8), rng.uniform(0.3, 0.45), rng.uniform(0.72, 0.78)
    return _finish(_table_like(hx, hy, height, 0.018, colour), (0, 0), (hx, hy), height, against_wall=False)


def coffee_table(rng: Rng, colour: str) -> Furniture:
    hx, hy, height = rng.uniform(0.4, 0.6), rng.uniform(0.23, 0.35), rng.uniform(0.4, 0.48)
    parts = _table_like(hx, hy, height, 0.02, colour)
    parts.append(box("shelf", (hx - 0.06, hy - 0.06, 0.01), (0, 0, 0.12), colour, 0.8))
    return _finish(parts, (0, 0), (hx, hy), height, against_wall=False)


def desk(rng: Rng, colour: str) -> Furniture:
    hx, hy, height = rng.uniform(0.5, 0.75), rng.uniform(0.3, 0.38), rng.uniform(0.73, 0.77)
    top = 0.018
    parts = [box("top", (hx, hy, top), (0, 0, height - top), colour)]
    for k, sx in enumerate((1, -1)):
        parts.append(
            box(
                f"side{k}",
                (0.015, hy - 0.01, (height - 2 * top) / 2),
                (sx * (hx - 0.02), 0, (height - 2 * top) / 2),
                colour,
                0.85,
            )
        )
    parts.append(box("modesty", (hx - 0.04, 0.01, 0.2), (0, hy - 0.03, height - 2 * top - 0.2), colour, 0.8))
    return _finish(parts, (0, 0), (hx, hy), height, against_wall=True)


def counter(rng: Rng, colour: str) -> Furniture:
    """Kitchen counter: a cabinet run (``colour``) under a stone top that overhangs the front."""
    hx, hy, height = rng.uniform(0.6, 1.2), rng.uniform(0.3, 0.33), rng.uniform(0.88, 0.92)
    stone = str(rng.choice(["charcoal", "white", "grey", "beige"]))
    top, overhang = 0.02, 0.025
    base_h = height - 2 * top
    parts = [
        box("plinth", (hx - 0.01, hy - 0.06, 0.05), (0, 0.05, 0.05), "charcoal"),
        box(
            "cabinets",
            (hx, hy - overhang / 2, (base_h - 0.1) / 2),
            (0, overhang / 2, 0.1 + (base_h - 0.1) / 2),
            colour,
        ),
        box("top", (hx, hy, top), (0, 0, height - top), stone),
    ]
    doors = max(1, round(hx / 0.3))
    for k in range(doors):
        x = -hx + (2 * k + 1) * hx / doors
        parts.append(
            box(
                f"handle{k}",
                (0.05, 0.006, 0.008),
                (x, -hy + overhang - 0.006, base_h - 0.1),
                "silver",
                collide=False,
            )
        )
    return _finish(parts, (0, 0), (hx, hy), height, against_wall=True)


def _carcass(hx, hy, height, colour, name_prefix="") -> list[Part]:
    """A closed cabinet body with a top slab and a drawer line; used by cabinet and nightstand."""
    top = 0.02
    return [
        box(
            "body",
            (hx - 0.01, hy - 0.01, (height - 2 * top) / 2),
            (0, 0, (height - 2 * top) / 2),
            colour,
            0.92,
        ),
        box("top", (hx, hy, top), (0, 0, height - top), colour),
        box(
            "drawer_line",
            (hx - 0.03, 0.0006, 0.003),
            (0, -hy + 0.0094, height - 0.16),
            "charcoal",
            collide=False,
        ),
        box("knob", (0.03, 0.008, 0.008), (0, -hy + 0.002, height - 0.1), "silver", collide=False),
    ]


def cabinet(rng: Rng, colour: str) -> Furniture:
    hx, hy, height = rng.uniform(0.4, 0.8), rng.uniform(0.2, 0.27), rng.uniform(0.75, 0.9)
    return _finish(_carcass(hx, hy, height, colour), (0, 0), (hx, hy), height, against_wall=True)


def nightstand(rng: Rng, colour: str) -> Furniture:
    hx, hy, height = rng.uniform(0.2, 0.27), rng.uniform(0.18, 0.22), rng.uniform(0.5, 0.6)
    return _finish(_carcass(hx, hy, height, colour), (0, 0), (hx, hy), height, against_wall=True)


def shelf(rng: Rng, colour: str) -> Furniture:
    """Open bookshelf: two sides, a back and boards; things go on the top board."""
    hx, hy, height = rng.uniform(0.3, 0.6), rng.uniform(0.15, 0.2), rng.uniform(0.8, 1.2)
    board = 0.015
    parts = [
        box("back", (hx, 0.006, height / 2), (0, hy - 0.006, height / 2), colour, 0.75),
        box("top", (hx, hy, board), (0, 0, height - board), colour),
    ]
    for k, sx in enumerate((1, -1)):
        parts.append(
            box(
                f"side{k}",
                (0.015, hy, (height - 2 * board) / 2),
                (sx * (hx - 0.015), 0, (height - 2 * board) / 2),
                colour,
                0.9,
            )
        )
    levels = int(height // 0.35)
    for k in range(levels):
        z = 0.05 + k * (height - 0.05) / max(levels, 1)
        parts.append(box(f"board{k}", (hx - 0.03, hy - 0.006, board), (0, -0.006, z), colour, 0.85))
    return _finish(parts, (0, 0), (hx, hy), height, against_wall=True)


def sofa(rng: Rng, colour: str) -> Furniture:
    hx, hy, seat = rng.uniform(0.8, 1.1), rng.uniform(0.4, 0.47), rng.uniform(0.42, 0.48)
    arm, back_d = rng.uniform(0.1, 0.15), rng.uniform(0.15, 0.2)
    back_h, arm_h, base_z = rng.uniform(0.8, 0.9), seat + rng.uniform(0.12, 0.18), 0.06
    parts = [box("base", (hx, hy, (0.3 - base_z) / 2), (0, 0, base_z + (0.3 - base_z) / 2), colour, 0.8)]
    for k, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        parts.append(
            cylinder(f"foot{k}", 0.02, base_z / 2, (sx * (hx - 0.06), sy * (hy - 0.06), base_z / 2), "walnut")
        )
    seat_hx, seat_hy = hx - arm, hy - back_d / 2
    parts.append(
        box("seat", (seat_hx, seat_hy, (seat - 0.3) / 2), (0, -back_d / 2, 0.3 + (seat - 0.3) / 2), colour)
    )
    parts.append(
        box(
            "back",
            (hx, back_d / 2, (back_h - 0.3) / 2),
            (0, hy - back_d / 2, 0.3 + (back_h - 0.3) / 2),
            colour,
            0.9,
        )
    )
    for k, sx in enumerate((1, -1)):
        parts.append(
            box(
                f"arm{k}",
                (arm / 2, hy, (arm_h - 0.3) / 2),
                (sx * (hx - arm / 2), 0, 0.3 + (arm_h - 0.3) / 2),
                colour,
                0.9,
            )
        )
    return _finish(parts, (0, -back_d / 2), (seat_hx, seat_hy), seat, against_wall=True)


def bed(rng: Rng, colour: str) -> Furniture:
    """Frame (``colour``), mattress, blanket and pillow; the surface is the blanket, head at +y."""
    hx, hy, height = rng.uniform(0.5, 0.9), rng.uniform(0.98, 1.05), rng.uniform(0.45, 0.55)
    blanket = str(rng.choice(["navy", "sage", "sky", "beige", "pink", "grey"]))
    frame_h, pillow_zone = 0.25, 0.42
    parts = [
        box("frame", (hx, hy, frame_h / 2), (0, 0, frame_h / 2), colour),
        box(
            "mattress",
            (hx - 0.02, hy - 0.02, (height - 0.015 - frame_h) / 2),
            (0, 0, frame_h + (height - 0.015 - frame_h) / 2),
            "white",
        ),
        box(
            "blanket",
            (hx - 0.01, hy - 0.02 - pillow_zone / 2, 0.0075),
            (0, -pillow_zone / 2, height - 0.0075),
            blanket,
        ),
        box("headboard", (hx, 0.03, 0.5), (0, hy + 0.03, 0.5), colour, 0.85),
        box("pillow", (min(0.3, hx - 0.1), 0.15, 0.05), (0, hy - 0.25, height + 0.035), "white", 0.97),
    ]
    surface_hy = hy - 0.02 - pillow_zone / 2
    return _finish(parts, (0, -pillow_zone / 2), (hx - 0.01, surface_hy), height, against_wall=True)

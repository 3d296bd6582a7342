"""Anchor objects: large, easy-to-name things on surfaces that instructions refer to ("in front of the
monitor", "left of the lamp"). Plates are anchors too and reuse ``objects.plate``.

Anchors face the front of their receptacle: their body -y axis is their "front" (the monitor's
screen, the laptop's open side), so labellers can resolve "in front of" from the yaw alone. Heavy
bases and light shades/screens keep the centre of mass low, so they stand after settling.
"""

from __future__ import annotations

import numpy as np

from .parts import Shape, box, capsule, cylinder, ellipsoid, make_shape, quat_about, sphere

Rng = np.random.Generator


def monitor(rng: Rng, colour: str) -> Shape:
    width, height = rng.uniform(0.24, 0.32), rng.uniform(0.15, 0.2)
    neck = rng.uniform(0.06, 0.1)
    bottom = 0.012 + neck
    return make_shape(
        [
            box("foot", (0.11, 0.08, 0.006), (0, 0, 0.006), colour, 0.9, density=4000.0),
            box("neck", (0.015, 0.01, neck / 2 + 0.02), (0, 0.025, 0.012 + neck / 2 + 0.02), colour, 0.8),
            box("frame", (width, 0.014, height), (0, 0.0, bottom + height), colour, density=300.0),
            box(
                "screen",
                (width - 0.01, 0.0006, height - 0.01),
                (0, -0.0146, bottom + height),
                "black",
                collide=False,
            ),
        ]
    )


def lamp(rng: Rng, colour: str) -> Shape:
    base_r, pole = rng.uniform(0.065, 0.085), rng.uniform(0.22, 0.32)
    shade_r, shade_h = rng.uniform(0.09, 0.13), rng.uniform(0.07, 0.09)
    shade_z = 0.025 + pole
    return make_shape(
        [
            cylinder("base", base_r, 0.0125, (0, 0, 0.0125), "charcoal", density=6000.0),
            capsule("pole", 0.008, pole / 2, (0, 0, 0.025 + pole / 2), "silver", density=2000.0),
            cylinder("shade", shade_r, shade_h, (0, 0, shade_z), colour, density=20.0),
            sphere("bulb", 0.025, (0, 0, shade_z - shade_h + 0.01), "cream", collide=False),
        ]
    )


def laptop(rng: Rng, colour: str) -> Shape:
    hx, hy = rng.uniform(0.15, 0.18), rng.uniform(0.105, 0.125)
    opening = rng.uniform(1.75, 2.0)  # rad between the closed and the open lid
    alpha = np.pi - opening
    hinge = np.array([0.0, hy, 0.018])
    direction = np.array([0.0, np.cos(alpha), np.sin(alpha)])
    lid_centre = hinge + hy * direction
    lid_q = quat_about("x", alpha)
    normal = np.array([0.0, -np.sin(alpha), np.cos(alpha)])  # lid +z, the screen side
    return make_shape(
        [
            box("base", (hx, hy, 0.009), (0, 0, 0.009), colour),
            box("keys", (0.85 * hx, 0.45 * hy, 0.0006), (0, 0.15 * hy, 0.0186), "charcoal", collide=False),
            box("lid", (hx, hy, 0.005), lid_centre, colour, 0.9, quat=lid_q, density=600.0),
            box(
                "screen",
                (0.92 * hx, 0.88 * hy, 0.0006),
                lid_centre + 0.0056 * normal,
                "black",
                quat=lid_q,
                collide=False,
            ),
        ]
    )


def plant(rng: Rng, colour: str) -> Shape:
    """Potted plant; ``colour`` is the pot's."""
    r, h = rng.uniform(0.05, 0.07), rng.uniform(0.08, 0.12)
    leaves = rng.uniform(1.4, 2.0) * r
    return make_shape(
        [
            cylinder("pot", r, h / 2, (0, 0, h / 2), colour, density=1500.0),
            cylinder("soil", 0.9 * r, 0.0006, (0, 0, h - 0.0004), "brown", 0.6, collide=False),
            ellipsoid(
                "leaves", (leaves, leaves, 1.1 * leaves), (0, 0, h + 0.9 * leaves), "green", 0.8, density=30.0
            ),
        ]
    )

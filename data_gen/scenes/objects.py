"""Graspable household objects built from primitives, one small function per category.

Each builder takes the scene's ``np.random.Generator`` and the object's colour name and returns a
``Shape`` laid out upright with its bottom at z = 0 before ``make_shape`` recentres it. Sizes are real
ones (metres): a can is 6.6 cm wide and 12 cm tall, a plate 20-26 cm across. Decorative parts
(``collide=False``: a bowl's dark inside, a phone's screen) add realism without changing physics.
Round fruit are slightly flattened ellipsoids so that they rest on their flat pole instead of rolling.
"""

from __future__ import annotations

import numpy as np

from .parts import (
    Shape,
    box,
    capsule,
    cylinder,
    ellipsoid,
    make_shape,
    quat_about,
    quat_mul,
    sphere,
)

Rng = np.random.Generator
_LYING = quat_about("y", np.pi / 2)  # a cylinder/capsule axis along body x


def _open_vessel(name_r, h, colour, rng, inside_shade=0.55) -> list:
    r = name_r
    return [
        cylinder("body", r, h / 2, (0, 0, h / 2), colour),
        cylinder("inside", 0.86 * r, 0.0006, (0, 0, h - 0.0004), colour, inside_shade, collide=False),
    ]


def cup(rng: Rng, colour: str) -> Shape:
    return make_shape(_open_vessel(rng.uniform(0.03, 0.042), rng.uniform(0.08, 0.11), colour, rng))


def glass(rng: Rng, colour: str) -> Shape:
    return make_shape(_open_vessel(rng.uniform(0.028, 0.036), rng.uniform(0.09, 0.13), colour, rng, 0.8))


def mug(rng: Rng, colour: str) -> Shape:
    r, h = rng.uniform(0.036, 0.045), rng.uniform(0.08, 0.1)
    parts = _open_vessel(r, h, colour, rng)
    parts.append(box("handle", (0.011, 0.006, 0.3 * h), (r + 0.009, 0, 0.52 * h), colour, 0.9))
    return make_shape(parts)


def bottle(rng: Rng, colour: str) -> Shape:
    r, body_h = rng.uniform(0.028, 0.038), rng.uniform(0.12, 0.19)
    neck_h = rng.uniform(0.035, 0.06)
    cap = str(rng.choice(["white", "black", "red", "silver"]))
    return make_shape(
        [
            cylinder("body", r, body_h / 2, (0, 0, body_h / 2), colour),
            ellipsoid("shoulder", (r, r, 0.6 * r), (0, 0, body_h), colour),
            cylinder("neck", 0.4 * r, neck_h / 2, (0, 0, body_h + 0.4 * r + neck_h / 2), colour),
            cylinder("cap", 0.46 * r, 0.008, (0, 0, body_h + 0.4 * r + neck_h + 0.006), cap),
        ]
    )


def can(rng: Rng, colour: str) -> Shape:
    r, h = rng.uniform(0.032, 0.034), rng.uniform(0.1, 0.125)
    return make_shape(
        [
            cylinder("body", r, h / 2, (0, 0, h / 2), colour),
            cylinder("lid", 0.9 * r, 0.0006, (0, 0, h - 0.0004), "silver", collide=False),
        ]
    )


def bowl(rng: Rng, colour: str) -> Shape:
    r, h = rng.uniform(0.06, 0.09), rng.uniform(0.045, 0.065)
    return make_shape(
        [
            cylinder("foot", 0.6 * r, 0.006, (0, 0, 0.006), colour, 0.9),
            cylinder("body", r, (h - 0.012) / 2, (0, 0, 0.012 + (h - 0.012) / 2), colour),
            cylinder("inside", 0.85 * r, 0.0006, (0, 0, h - 0.0004), colour, 0.7, collide=False),
        ]
    )


def plate(rng: Rng, colour: str) -> Shape:
    r = rng.uniform(0.1, 0.13)
    return make_shape(
        [
            cylinder("body", r, 0.008, (0, 0, 0.008), colour),
            cylinder("well", 0.7 * r, 0.0006, (0, 0, 0.0164), colour, 0.9, collide=False),
        ]
    )


def cake(rng: Rng, colour: str) -> Shape:
    r, h = rng.uniform(0.08, 0.11), rng.uniform(0.06, 0.09)
    icing = "white" if colour != "white" else "pink"
    parts = [
        cylinder("sponge", r, h / 2, (0, 0, h / 2), colour),
        cylinder("icing", 1.01 * r, 0.006, (0, 0, h + 0.006), icing),
    ]
    for k in range(int(rng.integers(3, 7))):
        angle = 2 * np.pi * k / 6 + rng.uniform(-0.2, 0.2)
        parts.append(
            sphere(f"cherry{k}", 0.011, (0.65 * r * np.cos(angle), 0.65 * r * np.sin(angle), h + 0.02), "red")
        )
    return make_shape(parts)


def box_(rng: Rng, colour: str) -> Shape:
    hx, hy, hz = rng.uniform(0.04, 0.09), rng.uniform(0.04, 0.08), rng.uniform(0.03, 0.07)
    return make_shape(
        [
            box("body", (hx, hy, hz), (0, 0, hz), colour),
            box("tape", (hx + 0.0004, 0.012, 0.0006), (0, 0, 2 * hz), colour, 0.75, collide=False),
        ]
    )


def book(rng: Rng, colour: str) -> Shape:
    hx, hy, hz = rng.uniform(0.07, 0.1), rng.uniform(0.1, 0.13), rng.uniform(0.01, 0.022)
    return make_shape(
        [
            box("cover_bottom", (hx, hy, 0.0015), (0, 0, 0.0015), colour),
            box("cover_top", (hx, hy, 0.0015), (0, 0, 2 * hz - 0.0015), colour),
            box("spine", (0.002, hy, hz), (-hx + 0.002, 0, hz), colour, 0.85),
            box("pages", (hx - 0.004, hy - 0.004, hz - 0.003), (0.001, 0, hz), "cream"),
        ]
    )


def _fruit(r, squash, colour, top_colour) -> list:
    return [
        ellipsoid("flesh", (r, r, squash * r), (0, 0, squash * r), colour),
        capsule("stem", 0.003, 0.007, (0, 0, 2 * squash * r + 0.004), top_colour, collide=False),
    ]


def apple(rng: Rng, colour: str) -> Shape:
    return make_shape(_fruit(rng.uniform(0.035, 0.045), 0.88, colour, "brown"))


def orange(rng: Rng, colour: str) -> Shape:
    return make_shape(_fruit(rng.uniform(0.035, 0.045), 0.9, colour, "green"))


def lemon(rng: Rng, colour: str) -> Shape:
    a = rng.uniform(0.034, 0.042)
    return make_shape([ellipsoid("flesh", (a, 0.78 * a, 0.7 * a), (0, 0, 0.7 * a), colour)])


def banana(rng: Rng, colour: str) -> Shape:
    """Three capsules along an arc (lying down); arc length between segment centres = segment length."""
    r, half, bend = 0.016, rng.uniform(0.026, 0.032), rng.uniform(0.3, 0.45)
    arc_radius = 2 * half / bend
    parts = []
    for k, angle in enumerate((-bend, 0.0, bend)):
        pos = (arc_radius * np.sin(angle), arc_radius * (1 - np.cos(angle)), r)
        parts.append(capsule(f"seg{k}", r, half, pos, colour, quat=quat_mul(quat_about("z", angle), _LYING)))
    end = np.asarray(parts[0].pos) - (half + r) * np.array([np.cos(-bend), np.sin(-bend), 0.0])
    parts.append(sphere("tip", 0.006, end, "brown", collide=False))
    return make_shape(parts)


def toy(rng: Rng, colour: str) -> Shape:
    """A toy car: body, cabin and four wheels."""
    hx, hy, wheel = rng.uniform(0.05, 0.07), rng.uniform(0.026, 0.034), rng.uniform(0.013, 0.017)
    parts = [
        box("body", (hx, hy, 0.014), (0, 0, wheel + 0.01), colour),
        box("cabin", (0.5 * hx, 0.9 * hy, 0.013), (-0.1 * hx, 0, wheel + 0.037), colour, 0.8),
    ]
    for k, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        pos = (sx * 0.65 * hx, sy * (hy + 0.002), wheel)
        parts.append(cylinder(f"wheel{k}", wheel, 0.006, pos, "black", quat=quat_about("x", np.pi / 2)))
    return make_shape(parts)


def duck(rng: Rng, colour: str) -> Shape:
    s = rng.uniform(0.8, 1.2)
    return make_shape(
        [
            ellipsoid("body", (0.045 * s, 0.034 * s, 0.028 * s), (0, 0, 0.028 * s), colour),
            sphere("head", 0.022 * s, (0.028 * s, 0, 0.062 * s), colour),
            ellipsoid("beak", (0.012 * s, 0.008 * s, 0.004 * s), (0.052 * s, 0, 0.06 * s), "orange"),
        ]
    )


def remote(rng: Rng, colour: str) -> Shape:
    hx, hy = rng.uniform(0.02, 0.025), rng.uniform(0.08, 0.1)
    parts = [box("body", (hx, hy, 0.01), (0, 0, 0.01), colour)]
    for k in range(3):
        button = "red" if k == 0 else "grey"
        parts.append(
            cylinder(f"button{k}", 0.005, 0.0008, (0, hy * (0.6 - 0.35 * k), 0.0205), button, collide=False)
        )
    return make_shape(parts)


def phone(rng: Rng, colour: str) -> Shape:
    hx, hy = rng.uniform(0.033, 0.038), rng.uniform(0.068, 0.078)
    screen = "charcoal" if colour == "black" else "black"
    return make_shape(
        [
            box("body", (hx, hy, 0.004), (0, 0, 0.004), colour),
            box("screen", (hx - 0.003, hy - 0.006, 0.0005), (0, 0, 0.0083), screen, collide=False),
        ]
    )


def vase(rng: Rng, colour: str) -> Shape:
    r, hb = rng.uniform(0.05, 0.075), rng.uniform(0.07, 0.11)
    neck = rng.uniform(0.04, 0.08)
    zc = hb + 0.001
    top = zc + 0.9 * hb
    return make_shape(
        [
            cylinder("base", 0.6 * r, 0.11 * hb, (0, 0, 0.11 * hb), colour, 0.85),
            ellipsoid("body", (r, r, hb), (0, 0, zc), colour),
            cylinder("neck", 0.35 * r, neck / 2, (0, 0, top + neck / 2), colour),
            cylinder("lip", 0.45 * r, 0.005, (0, 0, top + neck), colour, 0.9),
        ]
    )


def jar(rng: Rng, colour: str) -> Shape:
    r, h = rng.uniform(0.035, 0.05), rng.uniform(0.08, 0.13)
    lid = str(rng.choice(["silver", "white", "gold", "red"]))
    return make_shape(
        [
            cylinder("body", r, h / 2, (0, 0, h / 2), colour),
            cylinder("lid", 1.03 * r, 0.008, (0, 0, h + 0.008), lid),
        ]
    )


def sponge(rng: Rng, colour: str) -> Shape:
    hx, hy = rng.uniform(0.045, 0.055), rng.uniform(0.03, 0.035)
    return make_shape(
        [
            box("foam", (hx, hy, 0.012), (0, 0, 0.012), colour),
            box("scrub", (hx, hy, 0.003), (0, 0, 0.027), "green"),
        ]
    )


def tin(rng: Rng, colour: str) -> Shape:
    r, h = rng.uniform(0.05, 0.075), rng.uniform(0.05, 0.09)
    return make_shape(
        [
            cylinder("body", r, h / 2, (0, 0, h / 2), colour),
            cylinder("lid", r + 0.003, 0.008, (0, 0, h + 0.004), colour, 0.8),
        ]
    )


def cereal_box(rng: Rng, colour: str) -> Shape:
    hx, hy, hz = rng.uniform(0.08, 0.1), rng.uniform(0.03, 0.038), rng.uniform(0.11, 0.14)
    return make_shape(
        [
            box("body", (hx, hy, hz), (0, 0, hz), colour),
            box("label", (0.7 * hx, 0.0006, 0.4 * hz), (0, -hy - 0.0004, 1.15 * hz), "white", collide=False),
        ]
    )


def teapot(rng: Rng, colour: str) -> Shape:
    r = rng.uniform(0.06, 0.08)
    hz = 0.75 * r
    zc = hz + 0.001
    spout_q = quat_about("y", 0.9)  # tilt the spout up and out along +x
    return make_shape(
        [
            cylinder("base", 0.6 * r, 0.12 * hz, (0, 0, 0.12 * hz), colour, 0.85),
            ellipsoid("body", (r, r, hz), (0, 0, zc), colour),
            ellipsoid("lid", (0.5 * r, 0.5 * r, 0.2 * r), (0, 0, zc + 0.95 * hz), colour, 0.9),
            sphere("knob", 0.012, (0, 0, zc + 0.95 * hz + 0.2 * r), colour, 0.8),
            capsule("spout", 0.011, 0.035, (r + 0.015, 0, zc + 0.2 * hz), colour, quat=spout_q),
            box("handle", (0.01, 0.007, 0.45 * hz), (-r - 0.008, 0, zc + 0.1 * hz), colour, 0.9),
        ]
    )


def candle(rng: Rng, colour: str) -> Shape:
    r, h = rng.uniform(0.02, 0.035), rng.uniform(0.06, 0.15)
    return make_shape(
        [
            cylinder("wax", r, h / 2, (0, 0, h / 2), colour),
            capsule("wick", 0.0015, 0.005, (0, 0, h + 0.005), "black", collide=False),
        ]
    )


def tissue_box(rng: Rng, colour: str) -> Shape:
    hx, hy, hz = rng.uniform(0.1, 0.12), rng.uniform(0.055, 0.065), rng.uniform(0.04, 0.055)
    return make_shape(
        [
            box("body", (hx, hy, hz), (0, 0, hz), colour),
            ellipsoid("tissue", (0.035, 0.025, 0.015), (0, 0, 2 * hz + 0.005), "white", collide=False),
        ]
    )

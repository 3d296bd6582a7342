"""What can appear in a scene: object categories, anchors, floor clutter, obstacles and receptacles,
each with its shape builder, the colours it comes in and its physics (density, rolling).

These tables are data, edited to add a category; scene families pick from them by room tag. Densities
(kg/m^3) are effective ones for solid primitives standing in for hollow things, chosen so masses are
plausible (a mug ~0.3 kg, a can ~0.35 kg, a cereal box ~0.4 kg).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import furniture, landmarks, objects, obstacles
from .parts import Shape

Rng = np.random.Generator
KITCHEN, LIVING, BEDROOM = "kitchen", "living", "bedroom"
ALL_ROOMS = (KITCHEN, LIVING, BEDROOM)


@dataclass(frozen=True)
class ObjectKind:
    """A movable category (graspable object, anchor or floor clutter)."""

    category: str
    build: Callable[[Rng, str], Shape]
    colours: tuple[str, ...]
    density: float
    rooms: tuple[str, ...] = ALL_ROOMS
    rolls: bool = False  # round things get rolling friction


@dataclass(frozen=True)
class ObstacleKind:
    category: str
    build: Callable[[Rng, str], Shape]
    colours: tuple[str, ...]


@dataclass(frozen=True)
class ReceptacleKind:
    """A furniture kind; ``anchors`` fit on its top, ``neighbours`` (obstacle category, max count) stand
    around it and block some approaches."""

    category: str
    build: Callable[[Rng, str], furniture.Furniture]
    colours: tuple[str, ...]
    anchors: tuple[str, ...] = ()
    neighbours: tuple[tuple[str, int], ...] = ()


_BRIGHT = ("red", "blue", "green", "yellow", "orange", "purple", "pink")
_CERAMIC = ("white", "red", "blue", "green", "yellow", "black", "teal")
_WOOD = ("oak", "walnut", "birch", "white", "black")

OBJECTS: tuple[ObjectKind, ...] = (
    ObjectKind("cup", objects.cup, ("white", "red", "blue", "green", "yellow"), 450.0),
    ObjectKind("mug", objects.mug, _CERAMIC, 500.0),
    ObjectKind("glass", objects.glass, ("clear",), 450.0),
    ObjectKind("bottle", objects.bottle, ("green", "blue", "brown", "white", "clear"), 550.0),
    ObjectKind("can", objects.can, ("red", "silver", "blue", "green", "yellow", "black"), 850.0),
    ObjectKind("bowl", objects.bowl, ("white", "blue", "red", "green", "beige"), 450.0, (KITCHEN, LIVING)),
    ObjectKind("plate", objects.plate, ("white", "blue", "beige", "green"), 600.0, (KITCHEN, LIVING)),
    ObjectKind("cake", objects.cake, ("brown", "pink", "white", "yellow"), 450.0, (KITCHEN, LIVING)),
    ObjectKind("box", objects.box_, ("brown", "white", "red", "blue"), 250.0),
    ObjectKind("book", objects.book, _BRIGHT + ("black", "white", "navy"), 650.0, (LIVING, BEDROOM)),
    ObjectKind("apple", objects.apple, ("red", "green", "yellow"), 850.0, rolls=True),
    ObjectKind("orange", objects.orange, ("orange",), 850.0, rolls=True),
    ObjectKind("lemon", objects.lemon, ("yellow",), 850.0, (KITCHEN, LIVING), rolls=True),
    ObjectKind("banana", objects.banana, ("yellow",), 900.0, (KITCHEN, LIVING)),
    ObjectKind("toy", objects.toy, _BRIGHT, 500.0, (LIVING, BEDROOM)),
    ObjectKind("duck", objects.duck, ("yellow", "pink", "blue"), 200.0, (LIVING, BEDROOM), rolls=True),
    ObjectKind("remote", objects.remote, ("black", "grey", "white"), 800.0, (LIVING, BEDROOM)),
    ObjectKind("phone", objects.phone, ("black", "white", "blue", "pink"), 2000.0, (LIVING, BEDROOM)),
    ObjectKind(
        "vase",
        objects.vase,
        ("white", "blue", "green", "red", "black", "terracotta"),
        600.0,
        (LIVING, BEDROOM),
    ),
    ObjectKind("jar", objects.jar, ("yellow", "red", "orange", "brown", "green"), 900.0, (KITCHEN,)),
    ObjectKind("sponge", objects.sponge, ("yellow", "blue", "pink"), 80.0, (KITCHEN,)),
    ObjectKind("tin", objects.tin, ("red", "blue", "silver", "gold", "green"), 450.0, (KITCHEN, LIVING)),
    ObjectKind(
        "cereal_box", objects.cereal_box, ("red", "yellow", "blue", "green", "orange"), 160.0, (KITCHEN,)
    ),
    ObjectKind(
        "teapot", objects.teapot, ("white", "brown", "blue", "red", "black"), 400.0, (KITCHEN, LIVING)
    ),
    ObjectKind("candle", objects.candle, ("white", "red", "beige", "purple"), 900.0, (LIVING, BEDROOM)),
    ObjectKind("tissue_box", objects.tissue_box, ("white", "blue", "pink", "green"), 90.0, (LIVING, BEDROOM)),
)

ANCHORS: tuple[ObjectKind, ...] = (
    ObjectKind("monitor", landmarks.monitor, ("black", "white", "grey"), 800.0, (LIVING, BEDROOM)),
    ObjectKind("lamp", landmarks.lamp, ("white", "cream", "beige", "black", "sage"), 800.0),
    ObjectKind("laptop", landmarks.laptop, ("silver", "grey", "black"), 1500.0, (LIVING, BEDROOM)),
    ObjectKind("plate", objects.plate, ("white", "blue", "beige"), 600.0, (KITCHEN, LIVING)),
    ObjectKind("plant", landmarks.plant, ("terracotta", "white", "charcoal"), 800.0),
)

FLOOR_CLUTTER: tuple[ObjectKind, ...] = (
    ObjectKind("shoe", obstacles.shoe, ("black", "brown", "white", "blue"), 300.0, (LIVING, BEDROOM)),
    ObjectKind("basket", obstacles.basket, ("beige", "brown", "white"), 150.0),
    ObjectKind("storage_box", obstacles.storage_box, ("brown", "white", "blue", "grey"), 120.0),
    ObjectKind("toy", objects.toy, _BRIGHT, 500.0, (LIVING, BEDROOM)),
    ObjectKind("book", objects.book, _BRIGHT, 650.0, (LIVING, BEDROOM)),
)

OBSTACLES: dict[str, ObstacleKind] = {
    kind.category: kind
    for kind in (
        ObstacleKind("chair", obstacles.chair, _WOOD + ("red", "sage")),
        ObstacleKind("stool", obstacles.stool, ("black", "white", "oak", "red")),
        ObstacleKind("bin", obstacles.bin_, ("grey", "white", "black", "blue", "green")),
        ObstacleKind("plant", obstacles.floor_plant, ("terracotta", "white", "charcoal")),
        ObstacleKind("pouf", obstacles.pouf, ("beige", "grey", "navy", "terracotta", "sage")),
    )
}

RECEPTACLES: dict[str, ReceptacleKind] = {
    kind.category: kind
    for kind in (
        ReceptacleKind(
            "table", furniture.table, _WOOD, ("lamp", "plate", "laptop", "plant"), (("chair", 3),)
        ),
        ReceptacleKind(
            "desk", furniture.desk, _WOOD, ("monitor", "lamp", "laptop"), (("chair", 1), ("bin", 1))
        ),
        ReceptacleKind(
            "counter",
            furniture.counter,
            ("white", "grey", "sage", "navy", "oak"),
            ("plate", "plant"),
            (("stool", 2), ("bin", 1)),
        ),
        ReceptacleKind(
            "coffee_table", furniture.coffee_table, _WOOD, ("plate", "plant", "laptop"), (("pouf", 1),)
        ),
        ReceptacleKind("shelf", furniture.shelf, _WOOD, ("plant", "lamp"), (("plant", 1), ("bin", 1))),
        ReceptacleKind(
            "cabinet",
            furniture.cabinet,
            _WOOD + ("sage", "navy"),
            ("lamp", "monitor", "plant"),
            (("plant", 1), ("chair", 1)),
        ),
        ReceptacleKind("nightstand", furniture.nightstand, _WOOD, ("lamp",), (("bin", 1),)),
        ReceptacleKind(
            "sofa",
            furniture.sofa,
            ("grey", "navy", "beige", "sage", "brown", "terracotta"),
            (),
            (("pouf", 1), ("plant", 1)),
        ),
        ReceptacleKind("bed", furniture.bed, _WOOD + ("grey",), (), (("bin", 1),)),
    )
}


def objects_for(rooms: tuple[str, ...]) -> tuple[ObjectKind, ...]:
    """Object categories that belong in any of the given room tags."""
    return tuple(kind for kind in OBJECTS if set(kind.rooms) & set(rooms))


def anchors_for(rooms: tuple[str, ...], allowed: tuple[str, ...]) -> tuple[ObjectKind, ...]:
    return tuple(kind for kind in ANCHORS if kind.category in allowed and set(kind.rooms) & set(rooms))


def floor_clutter_for(rooms: tuple[str, ...]) -> tuple[ObjectKind, ...]:
    return tuple(kind for kind in FLOOR_CLUTTER if set(kind.rooms) & set(rooms))

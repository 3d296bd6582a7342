"""Scene families as named presets of one generator: a family only changes what the room contains and
how big it is; the layout and spec code is shared (``layout.py``, ``builder.py``).

Add a family by adding a ``FamilyConfig`` here and one line to ``registry._FAMILIES``; the
registry-wide tests then cover it.
"""

from __future__ import annotations

from dataclasses import dataclass

from .catalog import ALL_ROOMS, BEDROOM, KITCHEN, LIVING


@dataclass(frozen=True)
class FamilyConfig:
    """How one family samples a room. Ranges are inclusive ``(low, high)``; sizes in metres.

    ``receptacles`` are ``(category, weight)``; ``rooms`` are the catalog tags objects are drawn from.
    ``spawn_clearance`` keeps a square of that half-size around the room centre free, so every scene has
    a known collision-free place to put a robot base.
    """

    name: str
    rooms: tuple[str, ...]
    receptacles: tuple[tuple[str, float], ...]
    room_size: tuple[float, float] = (4.0, 7.0)
    wall_height: tuple[float, float] = (2.5, 2.8)
    n_receptacles: tuple[int, int] = (1, 3)
    objects_per_surface: tuple[int, int] = (1, 6)
    anchor_probability: float = 0.7
    twin_probability: float = 0.3  # same category, other colour: forces colour in referring expressions
    floor_clutter: tuple[int, int] = (0, 3)
    free_obstacles: tuple[int, int] = (0, 2)
    spawn_clearance: float = 0.6
    receptacle_clearance: float = 0.6  # free floor between two receptacles, so a base can pass
    floor_colours: tuple[str, ...] = ("oak", "walnut", "birch", "grey", "beige", "terracotta")
    wall_colours: tuple[str, ...] = ("cream", "white", "sky", "sage", "beige")
    settle_steps: int = 150


ROOM = FamilyConfig(
    name="room",
    rooms=ALL_ROOMS,
    receptacles=(
        ("table", 3.0),
        ("counter", 1.5),
        ("coffee_table", 1.5),
        ("desk", 1.0),
        ("shelf", 1.0),
        ("cabinet", 1.5),
        ("sofa", 1.0),
        ("bed", 0.5),
        ("nightstand", 0.5),
    ),
)

KITCHEN_FAMILY = FamilyConfig(
    name="kitchen",
    rooms=(KITCHEN,),
    receptacles=(("counter", 3.0), ("table", 2.0), ("cabinet", 1.0), ("shelf", 0.5)),
    room_size=(4.0, 6.0),
    floor_colours=("grey", "white", "terracotta", "beige", "oak"),
)

LIVING_ROOM = FamilyConfig(
    name="living_room",
    rooms=(LIVING,),
    receptacles=(("sofa", 2.0), ("coffee_table", 2.5), ("shelf", 1.0), ("cabinet", 1.5), ("table", 1.0)),
    room_size=(4.5, 7.0),
)

BEDROOM_FAMILY = FamilyConfig(
    name="bedroom",
    rooms=(BEDROOM,),
    receptacles=(("bed", 2.0), ("nightstand", 2.0), ("desk", 1.5), ("shelf", 1.0), ("cabinet", 0.5)),
    room_size=(4.0, 6.0),
    wall_colours=("cream", "white", "sky", "sage", "beige"),
)

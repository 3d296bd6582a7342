"""Versioned benchmark splits: which episodes the benchmark regenerates, by seed.

Benchmark scenes use base seeds reserved for them (``RESERVED_BASE_SEEDS``); ``unilm-nav gen``
refuses these, so no training scene can appear in the benchmark. Changing a split's content means a
new ``SPLIT_VERSION``; reports record it.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass

SPLIT_VERSION = 1
RESERVED_BASE_SEEDS = {"smoke": 900_001, "val": 900_002, "test": 900_003}
FAMILIES = ("room", "kitchen", "living_room", "bedroom")


@dataclass(frozen=True)
class EpisodeSpec:
    """One benchmark episode: regenerated from ``(family, base_seed, index)`` for ``robot`` and ``kind``."""

    split: str
    robot: str
    kind: str  # "pick" | "place" | "pick_and_place"
    relational: bool
    family: str
    base_seed: int
    index: int

    @property
    def key(self) -> str:
        rel = "-rel" if self.relational else ""
        return f"{self.split}/{self.robot}/{self.kind}{rel}/{self.family}/{self.index}"


def _grid(split: str, per_cell: int) -> tuple[EpisodeSpec, ...]:
    """Balanced over robot x task (pick, place, relational place, pick-and-place); families cycle."""
    seed = RESERVED_BASE_SEEDS[split]
    cells = [("pick", False), ("place", False), ("place", True), ("pick_and_place", False)]
    specs, index = [], 0
    for i in range(per_cell):
        for robot in ("stretch", "b2z1"):
            for kind, relational in cells:
                specs.append(EpisodeSpec(split, robot, kind, relational, FAMILIES[index % len(FAMILIES)], seed, index))
                index += 1
    return tuple(specs)


SPLITS: dict[str, tuple[EpisodeSpec, ...]] = {
    "smoke": _grid("smoke", 1),  # 8 episodes: one per robot x task cell, for CI
    "val": _grid("val", 8),  # 64
    "test": _grid("test", 25),  # 200
}


def get_split(name: str) -> tuple[EpisodeSpec, ...]:
    if name in SPLITS:
        return SPLITS[name]
    close = difflib.get_close_matches(name, list(SPLITS), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise KeyError(f"unknown benchmark split {name!r}{hint} Splits: {', '.join(SPLITS)}")

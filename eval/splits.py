"""Versioned benchmark splits: which episodes the benchmark regenerates, by seed.

Benchmark scenes use base seeds reserved for them (``RESERVED_BASE_SEEDS``); ``unilm-nav gen``
refuses these, so no training scene can appear in the benchmark. Changing a split's content means a
new ``SPLIT_VERSION``; reports record it.

A spec's ``index`` is a slot: slot ``i`` regenerates from the first of the scenes
``i * ATTEMPT_STRIDE + a`` (``a = 0, 1, ...``) whose episode labels (``episodes.regenerate``), so
slots never share a scene and a scene the labeller rejects does not leave a hole in the split.

Versions: 1 indexed scenes directly; 2 made the index a slot (``ATTEMPT_STRIDE`` scenes each) and
gave B2+Z1 place cells only families with surfaces below its camera (``families_for``); 3 checked
labels for arm-scene collision; 4 grew ``test`` to 240 pick-and-place episodes (its first 200 specs
are version 3's) and came with the scorer's new rules (grasp on the object, relation at rest, one arm
check, collisions along the motions: labels of data_gen ``LABEL_VERSION`` 3), so no figure of version
3 compares with one of version 4.
"""

from __future__ import annotations

from dataclasses import dataclass

from unilm_nav.data_gen.reserved_seeds import RESERVED_BASE_SEEDS

from unilm_nav.registry import lookup

SPLIT_VERSION = (
    4  # 4: test grows to 390 episodes (240 pick-and-place); the scorer's rules tightened (issue 24)
)
ATTEMPT_STRIDE = 16  # scenes per slot: slot i owns scene indices 16 i .. 16 i + 15
FAMILIES = ("room", "kitchen", "living_room", "bedroom")
ROBOTS = ("stretch", "b2z1")
# The B2+Z1's camera is 0.7 m up and a place surface must lie 0.1 m below it (else no view shows the
# top): kitchens hold only counters and cabinets (0.8-0.9 m) and under half the plain rooms have a
# coffee table or sofa, so its place episodes use living rooms and bedrooms (~80 % have one).
LOW_SURFACE_FAMILIES = ("living_room", "bedroom")


def families_for(robot: str, kind: str) -> tuple[str, ...]:
    """Scene families an episode of ``kind`` for ``robot`` can be generated in."""
    if robot == "b2z1" and kind in ("place", "pick_and_place"):
        return LOW_SURFACE_FAMILIES
    return FAMILIES


@dataclass(frozen=True)
class EpisodeSpec:
    """One benchmark episode: regenerated from ``(family, base_seed, slot index)`` for ``robot`` and ``kind``."""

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


def _grid(split: str, per_cell: int, chained_per_robot: int = 0) -> tuple[EpisodeSpec, ...]:
    """Balanced over robot x task (pick, place, relational place, pick-and-place), ``per_cell`` each;
    then ``chained_per_robot`` more pick-and-place episodes per robot, alternating robots. Families
    cycle; every spec takes the next slot."""
    seed = RESERVED_BASE_SEEDS[split]
    cells = [("pick", False), ("place", False), ("place", True), ("pick_and_place", False)]
    order = [(robot, cell) for _ in range(per_cell) for robot in ROBOTS for cell in cells]
    order += [(robot, ("pick_and_place", False)) for _ in range(chained_per_robot) for robot in ROBOTS]
    specs = []
    for index, (robot, (kind, relational)) in enumerate(order):
        families = families_for(robot, kind)
        specs.append(
            EpisodeSpec(split, robot, kind, relational, families[index % len(families)], seed, index)
        )
    return tuple(specs)


# Overall success rests on the pick-and-place episodes, so ``test`` carries many more of them: with
# 25 + 95 per robot, about 120 Stretch and 90 B2+Z1 ones label (a B2+Z1 slot labels about 3 times in 4),
# so Overall counts over 200 episodes and one episode moves it by half a point, not 2.3.
SPLITS: dict[str, tuple[EpisodeSpec, ...]] = {
    "smoke": _grid("smoke", 1),  # 8 episodes: one per robot x task cell, for CI
    "val": _grid("val", 8),  # 64
    "test": _grid("test", 25, chained_per_robot=95),  # 390: 150 single-task, 240 pick-and-place
}


def stratified_subset(specs: tuple[EpisodeSpec, ...], n: int | None) -> tuple[EpisodeSpec, ...]:
    """The ``n`` specs ``--episodes n`` scores: drawn round robin over the split's cells (task cell, then
    robot: Stretch pick, B2+Z1 pick, Stretch place, ...), each cell's specs in split order, and returned
    in split order. So ``--episodes 4`` is two robots x two cells, not four Stretch episodes; a cell runs
    out and the others go on. ``n`` None (or at least the split's size) is the whole split."""
    if n is None or n >= len(specs):
        return tuple(specs)
    cells: dict[tuple[str, bool], dict[str, list[EpisodeSpec]]] = {}
    for spec in specs:
        cells.setdefault((spec.kind, spec.relational), {}).setdefault(spec.robot, []).append(spec)
    queues = [iter(by_robot[robot]) for by_robot in cells.values() for robot in by_robot]
    chosen: set[str] = set()
    while len(chosen) < n:
        for queue in queues:
            spec = next(queue, None)
            if spec is not None and len(chosen) < n:
                chosen.add(spec.key)
    return tuple(spec for spec in specs if spec.key in chosen)


def get_split(name: str) -> tuple[EpisodeSpec, ...]:
    """The split's episode specs; a typo raises ``UnknownNameError`` (a ``KeyError``) with the nearest."""
    return lookup(name, SPLITS, "benchmark split")

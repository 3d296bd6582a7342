"""The typed config of ``unilm-nav gen``: one frozen dataclass per component, saved as JSON beside the
dataset.

``DatasetConfig`` is everything that decides the dataset's bytes (seed, robot, format, tasks,
families, image scale, shard size, every component's settings); ``GenConfig`` adds how one job runs
(output folder, which shards, workers, preview, progress bar), which never changes a byte. A rerun
into an existing folder must have the same ``DatasetConfig`` (``check_same``).
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field

from unilm_nav.errors import UserError

from .approach import ApproachConfig
from .episodes import RenderConfig
from .labelling import LabelConfig

TASK_KINDS = ("pick", "place")
TASK_CODES = {"pick": 1, "place": 2}  # fixed, so adding a task never changes another task's episodes


class GenConfigError(UserError, ValueError):
    """A dataset or job setting out of range, or a folder made with other settings; names the field."""


@dataclass(frozen=True)
class DatasetConfig:
    """What a dataset is: scenes ``0 .. scenes-1`` of shard seed ``seed`` (family of scene ``i`` is
    ``families[i % len(families)]``, all registered families when empty), one episode per task in
    ``tasks`` per scene, affordance answers in ``point_format`` (a CLI name, see ``point_formats``),
    ``shard_size`` scenes per shard. ``robot`` is a registered name or a robot file's path
    (``dataset_robot``: a file is copied into the dataset folder and recorded as ``robot/<name>``)."""

    scenes: int
    seed: int = 0
    robot: str = "stretch"
    point_format: str = "qwen3-vl"
    tasks: tuple[str, ...] = TASK_KINDS
    families: tuple[str, ...] = ()
    shard_size: int = 16
    render: RenderConfig = field(default_factory=RenderConfig)
    approach: ApproachConfig = field(default_factory=ApproachConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)

    def __post_init__(self) -> None:
        from .dataset_robot import gen_robot
        from .point_formats import grammar_of
        from .scenes import get_family

        if self.scenes < 1 or self.seed < 0 or self.shard_size < 1:
            raise GenConfigError(
                f"need scenes >= 1, seed >= 0, shard_size >= 1; got {self.scenes}, {self.seed}, {self.shard_size}"
            )
        if isinstance(self.robot, os.PathLike):  # a robot file's path, kept as text (config.json)
            object.__setattr__(self, "robot", os.fspath(self.robot))
        gen_robot(self.robot)  # a registered name or a robot file, with an arm gen can label
        grammar_of(self.point_format)
        for family in self.families:
            try:
                get_family(family)
            except KeyError as error:  # the registry's message lists the valid names
                raise GenConfigError(error.args[0]) from None
        bad = [t for t in self.tasks if t not in TASK_KINDS]
        if bad or not self.tasks or len(set(self.tasks)) != len(self.tasks):
            raise GenConfigError(f"tasks must be distinct names from {TASK_KINDS}, got {self.tasks}")

    @property
    def grammar(self) -> str:
        from .point_formats import grammar_of

        return grammar_of(self.point_format)

    def family_of(self, index: int) -> str:
        from .scenes import list_families

        families = self.families or list_families()
        return families[index % len(families)]

    def to_dict(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self)))


@dataclass(frozen=True)
class GenConfig:
    """One ``unilm-nav gen`` job: the dataset, where it goes, and how this job runs. ``shard`` is
    ``(i, n)``: this job writes the shards whose number is ``i`` modulo ``n``."""

    dataset: DatasetConfig
    out: str
    shard: tuple[int, int] = (0, 1)
    workers: int = 1
    preview: bool = False
    preview_scenes: int = 4
    progress: bool = True

    def __post_init__(self) -> None:
        i, n = self.shard
        if not (n >= 1 and 0 <= i < n):
            raise GenConfigError(f"--shard i/n needs 0 <= i < n, got {i}/{n}")
        if self.workers < 1:
            raise GenConfigError(f"--workers must be >= 1, got {self.workers}")
        from .reserved_seeds import RESERVED_BASE_SEEDS

        if self.dataset.seed in RESERVED_BASE_SEEDS.values():
            split = next(k for k, v in RESERVED_BASE_SEEDS.items() if v == self.dataset.seed)
            raise GenConfigError(
                f"--seed {self.dataset.seed} is reserved for the {split!r} benchmark split; training data must "
                f"come from other scenes (reserved: {sorted(RESERVED_BASE_SEEDS.values())})"
            )


def check_same(saved: dict, current: DatasetConfig, path: str) -> None:
    """Raise if a folder's saved dataset config differs from ``current``, naming the first field."""
    now = current.to_dict()

    def walk(a, b, prefix=""):
        if isinstance(a, dict) and isinstance(b, dict):
            for key in sorted(set(a) | set(b)):
                walk(a.get(key), b.get(key), f"{prefix}{key}.")
        elif a != b:
            raise GenConfigError(
                f"{path}: this folder holds a dataset made with {prefix.rstrip('.')}={a!r}, but this run has "
                f"{b!r}; use another --out, or the same settings to resume"
            )

    walk(saved, now)

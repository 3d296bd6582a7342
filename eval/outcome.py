"""The per-episode outcome the benchmark writes (one JSON line each) and the metrics read.

Stage fields are ``None`` when a stage did not run (a baseline without view selection, an episode
that failed earlier), so metrics condition on what ran, as OVMM's stage-wise success rates do.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

FAILURE_STAGES = ("navigation", "view_selection", "affordance", "base_pose", "manipulation")


@dataclass
class EpisodeOutcome:
    """What happened in one benchmark episode.

    ``kind`` is ``pick``, ``place`` or ``pick_and_place``. For ``pick_and_place``, ``find_obj``,
    ``pick``, ``find_rec`` and ``place`` are the chained stage results; single-task episodes fill
    only their own. ``failure_stage`` is the first stage that went wrong (automatic attribution).
    ``legs`` holds one record per leg (goal, label, diagnostics, execution); a ``pick_and_place``
    episode's diagnostics live there only (two legs), single-task ones also in the top-level fields.
    """

    key: str
    method: str
    robot: str
    kind: str
    relational: bool = False
    success: bool = False
    find_obj: bool | None = None
    pick: bool | None = None
    find_rec: bool | None = None
    place: bool | None = None
    view_correct: bool | None = None
    affordance_hit: bool | None = None
    affordance_pixel_error: float | None = None
    pose_feasible: bool | None = None
    pose_distance_to_feasible: float | None = None
    failure_stage: str | None = None
    failure_reason: str = ""
    parse_failures: int = 0
    retries: int = 0
    stage_latency_s: dict[str, float] = field(default_factory=dict)
    goal_pose: list[float] | None = None
    details: dict[str, Any] = field(default_factory=dict)
    legs: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.kind not in ("pick", "place", "pick_and_place"):
            raise ValueError(f"EpisodeOutcome.kind must be pick, place or pick_and_place, got {self.kind!r}")
        if self.failure_stage is not None and self.failure_stage not in FAILURE_STAGES:
            raise ValueError(
                f"EpisodeOutcome.failure_stage must be one of {FAILURE_STAGES}, got {self.failure_stage!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EpisodeOutcome:
        known = {k: v for k, v in data.items() if k in cls.__dataclass_fields__}
        return cls(**known)

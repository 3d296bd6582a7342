"""The pipeline's switches as one frozen config, with the paper's ablations as named presets.

``get_preset("no_view_selection")`` etc.; a typo lists the valid names with the nearest one. Each
paper ablation is the full method with one switch changed, so results compare one design choice at
a time; a few of our presets combine switches that were measured best together
(``affordance_zoom_pick``, ``affordance_zoom_pick_snap``, ``zoom_snap_repair``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from unilm_nav.errors import UserError
from unilm_nav.registry import lookup

from .geometry.point_snap import SnapConfig
from .pose_repair import RepairConfig
from .types import SamplingParams

STAGES = (
    "view_selection",
    "affordance",
    "affordance_zoom",
    "base_pose",
    "floor_point",
    "merged",
    "refinement",
)


class PipelineConfigError(UserError, ValueError):
    """A ``PipelineConfig`` field holds a value the pipeline cannot run with; the message names the field."""


def check_stage(name: str) -> str:
    """``name`` if it is one of ``STAGES``; else ``UnknownNameError`` (a ``KeyError``) with the nearest."""
    return lookup(name, {stage: stage for stage in STAGES}, "stage")


@dataclass(frozen=True)
class PipelineConfig:
    """Switches of the UniLM-Nav pipeline.

    - ``view_selection``: ask the model for the best of the K views (off: use the last view).
    - ``base_pose_reasoning``: ask for the base pose (off: the model grounds a floor point, lifted
      into the base frame, and that is the base position).
    - ``last_mile``: move at all (off: stay where object navigation ended and only turn to face).
    - ``heading``: ``"geometric"`` (face the lifted point) or ``"mllm"`` (use the model's theta).
    - ``merged_view_affordance``: one call returns the view ID and the point.
    - ``cot``: add an explicit "think step by step" to every prompt (answers are then parsed from
      free text, so constrained decoding is switched off for those calls).
    - ``stage_backends``: ``(stage, backend key)`` pairs; stages not named use ``"default"``.
    - ``affordance_refinement``: after reaching the pose, ground the target again in the new view
      (needs a re-observation source: the simulator in ``eval``).
    - ``affordance_zoom``: ground the target a second time on a crop of the selected view around the
      first point, enlarged back to the view's size by this factor (1: off). Why: a small model's
      image token covers more of the scene than a small object does, so its point lands on the right
      token but off the object; in the enlarged crop a token covers ``1 / zoom`` as much. The second
      point replaces the first when it parses (best effort: the first is kept otherwise).
      ``affordance_zoom_tasks`` names the task kinds that get it: on our tiny models the second look
      helped pick legs (a small object) and hurt place legs (a receptacle's top), so the
      ``affordance_zoom_pick`` preset zooms pick legs only.
    - ``affordance_snap``: move the point onto what the selected view's depth says is there (after
      the zoom, before lifting): the nearest small thing standing on the support for a pick, the
      nearest free spot with clearance on the support for a place (``geometry.point_snap``). Why:
      a point a few pixels beside a small object, or on a receptacle's rim, lifts to the table or
      the floor behind it. No labels and no model call: it uses only the depth view, and never
      moves a point to something farther than ``SnapConfig.radius_fraction`` of the image width.
    - ``pose_repair``: when the pose fails the obstacle-map and reach checks (``pose_check``), stand
      on the model's side of the target instead, where the arm reaches it, turning around the target
      until the footprint is free (``pose_repair``). Why: a small model often picks the right side
      but the wrong distance; re-asking it (``verify_pose``) does not fix that. Uses the depth
      views and the robot's geometry only.
    - ``verify_pose``: check the pose against an obstacle map and the arm's reach; re-ask once with
      the problems named.
    - ``self_consistency``: sample N answers per stage and take the majority (view) or medoid.
    - ``snap``: the tolerances ``affordance_snap`` uses (``geometry.point_snap.SnapConfig``);
      ``repair``: the search ``pose_repair`` runs (``pose_repair.RepairConfig``). Both are saved with
      the rest of the config (``to_dict``) whether or not their switch is on.
    """

    name: str = "default"
    view_selection: bool = True
    base_pose_reasoning: bool = True
    last_mile: bool = True
    heading: str = "geometric"
    merged_view_affordance: bool = False
    cot: bool = False
    affordance_refinement: bool = False
    affordance_zoom: float = 1.0
    affordance_zoom_tasks: tuple[str, ...] = ("pick", "place")
    affordance_snap: bool = False
    pose_repair: bool = False
    verify_pose: bool = False
    self_consistency: int = 1
    self_consistency_temperature: float = 0.7
    stage_backends: tuple[tuple[str, str], ...] = ()
    point_format: str | None = None
    constrained: bool = True
    max_retries: int = 2
    depth_window: int = 5
    sampling: SamplingParams = field(default_factory=lambda: SamplingParams(max_new_tokens=96))
    snap: SnapConfig = field(default_factory=SnapConfig)
    repair: RepairConfig = field(default_factory=RepairConfig)

    def __post_init__(self) -> None:
        """Refuse a value the pipeline cannot run with (``PipelineConfigError``, naming the field)."""
        if self.heading not in ("geometric", "mllm"):
            raise PipelineConfigError(
                f"PipelineConfig.heading must be 'geometric' or 'mllm', got {self.heading!r}"
            )
        if self.self_consistency < 1:
            raise PipelineConfigError(
                f"PipelineConfig.self_consistency must be >= 1, got {self.self_consistency}"
            )
        if not self.affordance_zoom >= 1.0:  # also refuses NaN
            raise PipelineConfigError(
                f"PipelineConfig.affordance_zoom must be >= 1 (1: off), got {self.affordance_zoom}"
            )
        from .episode import TASK_KINDS

        unknown = [kind for kind in self.affordance_zoom_tasks if kind not in TASK_KINDS]
        if unknown:
            raise PipelineConfigError(
                f"PipelineConfig.affordance_zoom_tasks: {unknown} are not task kinds; use {TASK_KINDS}"
            )
        if self.max_retries < 0:
            raise PipelineConfigError(f"PipelineConfig.max_retries must be >= 0, got {self.max_retries}")
        for stage, _ in self.stage_backends:
            try:
                check_stage(stage)
            except KeyError as error:
                raise PipelineConfigError(f"PipelineConfig.stage_backends: {error}") from None
        for name, kind in (("sampling", SamplingParams), ("snap", SnapConfig), ("repair", RepairConfig)):
            value = getattr(self, name)
            if not isinstance(value, kind):  # its own __post_init__ has checked its values
                raise PipelineConfigError(f"PipelineConfig.{name} must be a {kind.__name__}, got {value!r}")

    def backend_key(self, stage: str) -> str:
        return dict(self.stage_backends).get(stage, "default")

    def to_dict(self) -> dict:
        """Every field, the sub-configs (``sampling``, ``snap``, ``repair``) as nested dicts."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PipelineConfig:
        """The config ``to_dict`` wrote (JSON lists read back as tuples); an unknown field is refused."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise PipelineConfigError(f"PipelineConfig has no field(s) {unknown}; fields: {sorted(names)}")
        values = dict(data)
        for name, kind in (("sampling", SamplingParams), ("snap", SnapConfig), ("repair", RepairConfig)):
            if isinstance(values.get(name), dict):
                values[name] = kind(
                    **{k: tuple(v) if isinstance(v, list) else v for k, v in values[name].items()}
                )
        if "affordance_zoom_tasks" in values:
            values["affordance_zoom_tasks"] = tuple(values["affordance_zoom_tasks"])
        if "stage_backends" in values:
            values["stage_backends"] = tuple(tuple(pair) for pair in values["stage_backends"])
        return cls(**values)


_BASE = PipelineConfig()
PRESETS: dict[str, PipelineConfig] = {
    "default": _BASE,
    "no_view_selection": dataclasses.replace(_BASE, name="no_view_selection", view_selection=False),
    "no_base_pose_reasoning": dataclasses.replace(
        _BASE, name="no_base_pose_reasoning", base_pose_reasoning=False
    ),
    "no_last_mile": dataclasses.replace(_BASE, name="no_last_mile", last_mile=False),
    "mllm_heading": dataclasses.replace(_BASE, name="mllm_heading", heading="mllm"),
    "merged_view_affordance": dataclasses.replace(
        _BASE, name="merged_view_affordance", merged_view_affordance=True
    ),
    "cot": dataclasses.replace(_BASE, name="cot", cot=True, sampling=SamplingParams(max_new_tokens=384)),
    "thinking_base_pose": dataclasses.replace(
        _BASE, name="thinking_base_pose", stage_backends=(("base_pose", "thinking"),)
    ),
    "affordance_refinement": dataclasses.replace(
        _BASE, name="affordance_refinement", affordance_refinement=True
    ),
    "affordance_zoom": dataclasses.replace(_BASE, name="affordance_zoom", affordance_zoom=2.0),
    "affordance_zoom_pick": dataclasses.replace(
        _BASE, name="affordance_zoom_pick", affordance_zoom=2.0, affordance_zoom_tasks=("pick",)
    ),
    "affordance_snap": dataclasses.replace(_BASE, name="affordance_snap", affordance_snap=True),
    # Two switches: the pick-only zoom (the demo's earlier preset) and then the snap.
    "affordance_zoom_pick_snap": dataclasses.replace(
        _BASE,
        name="affordance_zoom_pick_snap",
        affordance_zoom=2.0,
        affordance_zoom_tasks=("pick",),
        affordance_snap=True,
    ),
    "pose_repair": dataclasses.replace(_BASE, name="pose_repair", pose_repair=True),
    # The geometry around the model: the pick-only zoom, the snap and the pose repair together.
    "zoom_snap_repair": dataclasses.replace(
        _BASE,
        name="zoom_snap_repair",
        affordance_zoom=2.0,
        affordance_zoom_tasks=("pick",),
        affordance_snap=True,
        pose_repair=True,
    ),
    "verify_pose": dataclasses.replace(_BASE, name="verify_pose", verify_pose=True),
    "self_consistency": dataclasses.replace(_BASE, name="self_consistency", self_consistency=5),
}


def get_preset(name: str) -> PipelineConfig:
    """The named preset; an unknown name raises ``UnknownNameError`` (a ``KeyError``) with the valid
    names and the nearest."""
    return lookup(name, PRESETS, "pipeline preset")

"""What the pipeline returns per episode, and its JSON form (``result.json``)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .goal_message import DEFAULT_WORLD_FRAME, NavGoal, Stamp, goal_from_pose


@dataclass
class StageRecord:
    """One stage's account: raw model texts, whether the answer parsed, retries and times (s).

    ``sampling`` is every decoding setting the backend applied (``backends.prompting.effective_sampling``);
    ``notes`` what the parse changed in an accepted answer (a coordinate clipped to the image)."""

    name: str
    status: str = "ok"  # "ok" | "failed" | "skipped"
    raw_texts: list[str] = field(default_factory=list)
    parsed: Any = None
    error: str = ""
    retries: int = 0
    latency_s: float = 0.0
    model_time_s: float = 0.0
    backend: str = ""
    sampling: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


@dataclass
class PipelineResult:
    """The pipeline's output for one episode (DESIGN.md, "Pipeline output").

    Pixels are in the selected view as stored; ``target_base`` is metres in the selected view's base
    frame; ``local_pose`` is ``(x, y, theta)`` in that frame, ``world_pose`` in the world frame.
    ``status`` is ``"ok"`` or ``"failed"`` with ``failed_stage`` and ``failure`` saying why.
    ``world_frame`` names the world frame (a navigation stack's ``frame_id``) and ``stamp`` is the
    newest observation's time, when the episode carries them (``engine.api``); :meth:`nav_goal` and
    the JSON's ``nav_goal`` give the goal as ``geometry_msgs/PoseStamped`` (``engine.goal_message``).
    ``pipeline_config`` is the whole ``PipelineConfig`` that produced it (``PipelineConfig.to_dict``,
    read back by ``PipelineConfig.from_dict``), snap and repair settings included, so a result
    file says how it was made; ``preset`` is only that config's name.
    """

    episode_id: str
    preset: str
    robot: str
    task: dict
    status: str = "ok"
    failed_stage: str = ""
    failure: str = ""
    selected_view: int | None = None
    affordance_pixel: tuple[float, float] | None = None
    affordance_raw: str = ""
    target_base: tuple[float, float, float] | None = None
    target_world: tuple[float, float, float] | None = None
    local_pose: tuple[float, float, float] | None = None
    world_pose: tuple[float, float, float] | None = None
    arm_reach: float | None = None
    arm_lift: float | None = None
    pose_problems: list[str] = field(default_factory=list)
    stages: list[StageRecord] = field(default_factory=list)
    prompt_version: str = ""
    total_latency_s: float = 0.0
    world_frame: str = DEFAULT_WORLD_FRAME
    stamp: Stamp | None = None
    pipeline_config: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def stage(self, name: str) -> StageRecord | None:
        return next((s for s in self.stages if s.name == name), None)

    def nav_goal(self) -> NavGoal | None:
        """The goal for a navigation stack, or ``None`` when the episode failed (nothing to send)."""
        if not self.ok or self.world_pose is None:
            return None
        return goal_from_pose(self.world_pose, self.world_frame, self.stamp, self.arm_reach, self.arm_lift)

    def to_dict(self) -> dict:
        goal = self.nav_goal()
        return {**_jsonable(asdict(self)), "nav_goal": None if goal is None else goal.to_dict()}

    def write_json(self, path: str | Path) -> Path:
        path = Path(path)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        tmp.replace(path)
        return path


def _jsonable(value: Any) -> Any:
    """Dataclass-as-dict values made JSON-safe (numpy scalars, tuples, nested answers)."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if hasattr(value, "__dataclass_fields__"):
        return _jsonable(asdict(value))
    return value

"""What a method hands the benchmark for one leg: the goal it wants executed, and how it got there.

Every method (the pipeline with any preset and backend, or a baseline) answers with a ``Goal``:
the chosen view, the affordance pixel in it, the lifted target point (the grasp point of a pick, the
placement point of a place; world, m), the world base pose ``(x, y, theta)`` and the arm settings.
``failed_stage`` names the pipeline stage that produced no usable answer, if any; stage latencies,
retries and unparseable answers come from the pipeline's stage records.
"""

from __future__ import annotations

from dataclasses import dataclass, field

# Pipeline stage -> the benchmark's failure stage (outcome.FAILURE_STAGES) it belongs to.
PIPELINE_STAGE_TO_FAILURE = {
    "view_selection": "view_selection",
    "merged": "view_selection",
    "affordance": "affordance",
    "affordance_zoom": "affordance",
    "lifting": "affordance",
    "refinement": "affordance",
    "base_pose": "base_pose",
    "floor_point": "base_pose",
}


@dataclass(frozen=True)
class Goal:
    view: int | None = None
    pixel: tuple[float, float] | None = None
    target_world: tuple[float, float, float] | None = None
    pose_world: tuple[float, float, float] | None = None
    arm_reach: float | None = None
    arm_lift: float | None = None
    failed_stage: str = ""
    failure: str = ""
    stage_latency_s: dict[str, float] = field(default_factory=dict)
    retries: int = 0
    parse_failures: int = 0
    raw: dict = field(default_factory=dict)
    notes: dict = field(default_factory=dict)  # stage -> its record's notes (clipped coordinates, readings)

    @property
    def ok(self) -> bool:
        return not self.failed_stage and self.pose_world is not None and self.target_world is not None

    def to_dict(self) -> dict:
        return {
            "view": self.view,
            "pixel": _floats(self.pixel),
            "target_world": _floats(self.target_world),
            "pose_world": _floats(self.pose_world),
            "arm_reach": self.arm_reach,
            "arm_lift": self.arm_lift,
            "failed_stage": self.failed_stage,
            "failure": self.failure,
        }


def _floats(values):
    return None if values is None else [round(float(v), 5) for v in values]


def goal_from_pipeline(result) -> Goal:
    """A ``Goal`` from an engine ``PipelineResult`` (its stage records give latency and retries)."""
    latency, retries, unparsed = {}, 0, 0
    for stage in result.stages:
        if stage.status == "skipped":
            continue
        latency[stage.name] = latency.get(stage.name, 0.0) + float(stage.latency_s)
        if stage.raw_texts:  # a model stage: every retry followed an answer that did not parse
            retries += int(stage.retries)
            unparsed += int(stage.retries) + (1 if stage.status == "failed" else 0)
    return Goal(
        view=result.selected_view,
        pixel=None if result.affordance_pixel is None else tuple(float(v) for v in result.affordance_pixel),
        target_world=None if result.target_world is None else tuple(float(v) for v in result.target_world),
        pose_world=None if result.world_pose is None else tuple(float(v) for v in result.world_pose),
        arm_reach=result.arm_reach,
        arm_lift=result.arm_lift,
        failed_stage="" if result.ok else (result.failed_stage or "pipeline"),
        failure=result.failure,
        stage_latency_s=latency,
        retries=retries,
        parse_failures=unparsed,
        raw={s.name: s.raw_texts[-1] for s in result.stages if s.raw_texts},
        notes={s.name: list(s.notes) for s in result.stages if s.notes},
    )

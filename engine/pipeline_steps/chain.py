"""``steps_for``: the chain of steps a ``PipelineConfig`` (a preset) runs, in order.

The one place the config's switches become steps. The chain, with the optional steps in brackets:

    view_selection (or the last view) → affordance          (or: merged, both in one call)
    → [affordance_zoom] → [affordance_snap] → lifting
    → base_pose → heading → world                           (or: floor_point → heading → world;
                                                             or: no last mile, base_pose → world)
    → [verify_pose] → [pose_repair] → [refinement]

``Pipeline(backends, config, steps=...)`` runs another chain (a step left out, or one of the
caller's own ``Step`` objects put in).
"""

from __future__ import annotations

from ..pipeline_config import PipelineConfig
from .affordance_snap import AffordanceSnap
from .affordance_zoom import AffordanceZoom, ZoomConfig
from .base_pose import BasePose, FloorPoint, StayInPlace
from .grounding import Affordance, LastView, MergedViewAffordance, ViewSelection
from .heading import Heading, HeadingConfig, World
from .lifting import LiftConfig, Lifting
from .pose_checks import PoseRepair, VerifyPose
from .refinement import Refinement
from .state import Step


def pose_steps(config: PipelineConfig) -> list[Step]:
    """The steps that make the pose from the lifted target (re-run by ``verify_pose`` on a rejection)."""
    if not config.last_mile:
        return [StayInPlace(), World()]
    where = BasePose() if config.base_pose_reasoning else FloorPoint(LiftConfig.of(config))
    return [where, Heading(HeadingConfig.of(config)), World()]


def steps_for(config: PipelineConfig) -> list[Step]:
    """The chain ``config`` runs (module docstring)."""
    if config.merged_view_affordance:
        steps: list[Step] = [MergedViewAffordance()]
    else:
        steps = [ViewSelection() if config.view_selection else LastView(), Affordance()]
    if config.affordance_zoom > 1.0:
        steps.append(AffordanceZoom(ZoomConfig.of(config)))
    if config.affordance_snap:
        steps.append(AffordanceSnap(config.snap))
    steps.append(Lifting(LiftConfig.of(config)))
    pose = pose_steps(config)
    steps += pose
    if config.verify_pose and config.last_mile and config.base_pose_reasoning:
        steps.append(VerifyPose(reask=tuple(pose)))
    if config.pose_repair and config.last_mile:
        steps.append(PoseRepair(config.repair))
    if config.affordance_refinement:
        steps.append(Refinement())
    return steps

"""Per-stage diagnostics against the labels, and the first stage that went wrong (automatic error
breakdown; the paper did it by hand).

Definitions (one leg; all from the simulator's labels, never from a model):

- navigation wrong: the target is visible in none of the K views (object navigation failed), or a
  chained place leg's scripted drive to the receptacle failed;
- view acceptable: the chosen view's label score is at least ``VIEW_SCORE_RATIO`` x the best view's,
  and a feasible base pose is reachable from it (``labels.view``); several views can be acceptable;
- affordance hit, pick: the pixel lies on the target's mask in the chosen view (``entity_image``);
  place: its lifted point (as the method lifted it) lies on the receptacle's top surface, inside the
  edge margin, clear of things standing there and inside the instruction's relation (the same
  checks the place label satisfies); pixel error: distance to the label pixel, same view only;
- pose feasible: the base can drive to it (footprint free on the true grid, a path from where it
  stands) and IK reaches the method's target point from it; distance to the nearest feasible pose:
  xy distance to the label's feasible set (``base_pose.feasible["poses_world"]``), or to the label
  pose when the set is not recorded.

The first wrong stage, in pipeline order: navigation, view_selection (unusable answer, or a view
that is not acceptable), affordance (unusable answer or no depth, a miss, or a lifted point off the
target), base_pose (unusable answer, undrivable pose, IK failure), else manipulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .goal import PIPELINE_STAGE_TO_FAILURE

VIEW_SCORE_RATIO = 0.8


@dataclass(frozen=True)
class LegDiagnostics:
    view_correct: bool | None
    affordance_hit: bool | None
    affordance_pixel_error: float | None
    pose_feasible: bool | None
    pose_distance_to_feasible: float | None
    pose_problem: str = ""

    def to_dict(self) -> dict:
        import dataclasses

        return dataclasses.asdict(self)


def view_acceptable(view_label, view: int) -> bool:
    if not 0 <= view < len(view_label.scores):
        return False
    best = view_label.scores[view_label.best_view]
    return bool(view_label.reachable[view]) and view_label.scores[view] >= VIEW_SCORE_RATIO * best - 1e-9


def place_point_valid(leg, point) -> bool:
    """Whether world ``point`` (m) is a valid placement on the leg's receptacle (module docstring)."""
    labels, info = leg.labels, leg.rendered.info
    target = leg.rendered.approach.target
    surface = info.entity(leg.receptacle_name).surface
    cfg_tolerance = 0.015
    margin = (
        labels.affordance.margin
        if labels.affordance.margin is not None
        else max(0.05, target.held_radius + 0.01)
    )
    p = np.asarray(point, dtype=np.float64)
    if abs(p[2] - surface.height) > cfg_tolerance or not surface.rect.contains(p[None, :2], margin)[0]:
        return False
    for thing in info.on(leg.receptacle_name):
        if (
            np.hypot(*(p[:2] - np.asarray(thing.position[:2])))
            < np.hypot(*thing.half_extents[:2]) + target.held_radius + 0.02
        ):
            return False
    return labels.relation is None or bool(labels.relation.holds(p[None, :2])[0])


def affordance_hit(leg, goal) -> bool | None:
    if goal.view is None or goal.pixel is None:
        return None
    view = leg.rendered.views[goal.view]
    height, width = view.entity_image.shape
    u, v = goal.pixel
    if not (0 <= u < width and 0 <= v < height):
        return False
    if leg.kind == "pick":
        return bool(view.entity_image[int(v), int(u)] == leg.rendered.info.entity_index(leg.object_name))
    return False if goal.target_world is None else place_point_valid(leg, goal.target_world)


def pose_check(leg, goal, drive=None) -> tuple[bool | None, str]:
    """``(feasible, problem)`` of the goal pose; ``drive`` reuses an execution's drive result."""
    from unilm_nav.data_gen.motion_check import IK_TOLERANCE, hand_point
    from unilm_nav.engine.geometry import world_to_base
    from unilm_nav.engine.geometry.frames import base_pose_to_matrix
    from unilm_nav.engine.geometry.ik import solve_position_ik

    from .drive import drive_to_goal

    if goal.pose_world is None or goal.target_world is None:
        return None, ""
    robot = leg.episode.robot_config
    if drive is None:
        drive = drive_to_goal(leg.rendered.grid, robot, leg.start_pose, goal.pose_world, leg.scene.info.room)
    if not drive.success:
        return False, drive.reason
    # The scorer's IK (data_gen.motion_check): its tolerance, at the hand point (place: the release point
    # above the target), so a pose this diagnostic calls feasible is one the execution can reach.
    half_height = leg.rendered.approach.target.object_half_height if leg.kind == "place" else 0.0
    hand = hand_point(leg.kind, goal.target_world, half_height)
    ik = solve_position_ik(
        robot, world_to_base(base_pose_to_matrix(*goal.pose_world), hand), tolerance_m=IK_TOLERANCE
    )
    return (
        (True, "")
        if ik.success
        else (False, f"IK cannot reach the target point from the pose ({ik.message})")
    )


def pose_distance(leg, goal) -> float | None:
    if goal.pose_world is None:
        return None
    label = leg.labels.base_pose
    poses = np.asarray(label.feasible.get("poses_world") or [label.pose_world], dtype=np.float64).reshape(
        -1, 3
    )
    return float(np.hypot(*(poses[:, :2] - np.asarray(goal.pose_world[:2])).T).min())


def diagnose(leg, goal, drive=None) -> LegDiagnostics:
    error = None
    if goal.pixel is not None and goal.view == leg.labels.view.best_view:
        error = float(math.hypot(goal.pixel[0] - leg.labels.pixel[0], goal.pixel[1] - leg.labels.pixel[1]))
    feasible, problem = pose_check(leg, goal, drive)
    return LegDiagnostics(
        view_correct=None if goal.view is None else view_acceptable(leg.labels.view, goal.view),
        affordance_hit=affordance_hit(leg, goal),
        affordance_pixel_error=error,
        pose_feasible=feasible,
        pose_distance_to_feasible=pose_distance(leg, goal),
        pose_problem=problem,
    )


def first_wrong_stage(leg, goal, diagnostics: LegDiagnostics, execution) -> tuple[str, str]:
    """``(stage, reason)`` for a failed leg (module docstring)."""
    labels = leg.labels
    if max(labels.view.visible_pixels) == 0:
        return "navigation", "the target is visible in none of the views"
    failed = PIPELINE_STAGE_TO_FAILURE.get(goal.failed_stage, "base_pose") if goal.failed_stage else ""
    if failed == "view_selection":
        return failed, f"no usable view answer ({goal.failure})"
    if diagnostics.view_correct is False:
        k, best = goal.view, labels.view.best_view
        return "view_selection", (
            f"view {k} (score {labels.view.scores[k]:.2f}) is not acceptable; the best is view "
            f"{best} (score {labels.view.scores[best]:.2f})"
        ) if 0 <= k < len(labels.view.scores) else f"view {k} does not exist"
    if failed == "affordance":
        return failed, f"no usable affordance point ({goal.failure})"
    if diagnostics.affordance_hit is False:
        where = "on the target" if leg.kind == "pick" else "in the valid region of the receptacle's top"
        return "affordance", f"the affordance point is not {where}"
    if execution is not None and execution.stage == "affordance":
        return "affordance", execution.reason
    if failed == "base_pose":
        return failed, f"no usable base pose ({goal.failure})"
    if execution is not None and execution.stage == "base_pose":
        return "base_pose", execution.reason
    if diagnostics.pose_feasible is False:
        return "base_pose", diagnostics.pose_problem
    reason = execution.reason if execution is not None else "the manipulation failed"
    return (execution.stage if execution is not None and execution.stage else "manipulation"), reason

"""One episode, scored: execute the method's goals leg by leg and write the ``EpisodeOutcome``.

Stage results follow OVMM's columns. Pick leg: ``find_obj`` = the base reached the method's pick
goal pose (the last-mile "navigate to the object"; object navigation itself is scripted and always
ends with the target in view), ``pick`` = the grasp succeeded. Place leg: ``find_rec`` = the
scripted drive to the receptacle (chained episodes) and the last-mile drive to the method's place
goal both succeeded, ``place`` = the released object came to rest on the receptacle. Single-task
episodes fill their own two; ``metrics`` chains all four only for ``pick_and_place``.

Diagnostics are computed for every leg, executed or not (they measure the method's answers); a
chained episode keeps them per leg in ``legs`` and its top-level diagnostic fields stay empty.
"""

from __future__ import annotations

from .attribution import diagnose, first_wrong_stage
from .execute import execute_leg, scripted_navigation
from .outcome import EpisodeOutcome


def _leg_record(leg, goal, diagnostics, execution) -> dict:
    return {
        "kind": leg.kind,
        "leg_id": leg.leg_id,
        **diagnostics.to_dict(),
        "goal": goal.to_dict(),
        "executed": execution is not None,
        "reached": None if execution is None else execution.reached,
        "success": None if execution is None else execution.success,
        "reason": "" if execution is None else execution.reason,
        "execution": {} if execution is None else execution.details,
        "label": {
            "view": leg.labels.view.best_view,
            "pixel": [float(v) for v in leg.labels.pixel],
            "pose_world": [round(float(v), 4) for v in leg.labels.base_pose.pose_world],
            "target_world": [round(float(v), 4) for v in leg.labels.target_world],
        },
        "stage_latency_s": dict(goal.stage_latency_s),
        "raw": dict(goal.raw),
        "notes": dict(goal.notes),
    }


def _mean_latency(goals) -> dict[str, float]:
    stages = sorted({s for g in goals for s in g.stage_latency_s})
    return {s: sum(g.stage_latency_s.get(s, 0.0) for g in goals) / len(goals) for s in stages}


def score_episode(episode, goals, method: str) -> EpisodeOutcome:
    """Execute ``goals`` (one per leg of ``episode``, a ``BenchmarkEpisode``) and score the episode."""
    spec = episode.spec
    outcome = EpisodeOutcome(
        key=spec.key,
        method=method,
        robot=spec.robot,
        kind=spec.kind,
        relational=spec.relational,
        parse_failures=sum(g.parse_failures for g in goals),
        retries=sum(g.retries for g in goals),
        stage_latency_s=_mean_latency(goals),
    )
    outcome.details = {
        "scene_index": episode.scene_index,
        "rejected_scenes": list(episode.rejected),
        "family": spec.family,
    }
    records, failure = [], None
    executions = [None] * len(episode.legs)
    first, ex = episode.legs[0], execute_leg(episode.legs[0], goals[0])
    executions[0] = ex
    if first.kind == "pick":
        outcome.find_obj, outcome.pick = ex.reached, ex.success
    else:
        outcome.find_rec, outcome.place = ex.reached, ex.success
    diag = [diagnose(first, goals[0])]
    if not ex.success:
        failure = first_wrong_stage(first, goals[0], diag[0], ex)
    if spec.kind == "pick_and_place":
        leg, goal = episode.legs[1], goals[1]
        diag.append(diagnose(leg, goal))
        if ex.success:
            nav = scripted_navigation(leg, goals[0].pose_world)
            if not nav.success:
                outcome.find_rec, outcome.place = False, False
                failure = ("navigation", nav.reason)
            else:
                executions[1] = execute_leg(leg, goal)
                outcome.find_rec, outcome.place = executions[1].reached, executions[1].success
                if not executions[1].success:
                    failure = first_wrong_stage(leg, goal, diag[1], executions[1])
        else:
            outcome.find_rec, outcome.place = False, False
        outcome.success = bool(outcome.pick and outcome.place)
    else:
        outcome.success = ex.success
        d = diag[0]
        outcome.view_correct, outcome.affordance_hit = d.view_correct, d.affordance_hit
        outcome.affordance_pixel_error, outcome.pose_feasible = d.affordance_pixel_error, d.pose_feasible
        outcome.pose_distance_to_feasible = d.pose_distance_to_feasible
        outcome.goal_pose = None if goals[0].pose_world is None else [float(v) for v in goals[0].pose_world]
    for leg, goal, d, execution in zip(episode.legs, goals, diag, executions):
        records.append(_leg_record(leg, goal, d, execution))
    outcome.legs = records
    if not outcome.success and failure is not None:
        outcome.failure_stage, outcome.failure_reason = failure
    return outcome

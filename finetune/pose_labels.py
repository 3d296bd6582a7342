"""Which of a record's feasible base poses the model is taught to answer (``DataConfig.base_pose_label``).

Why: data_gen labels the feasible pose with the most clearance (then the shortest path) at the
preferred reach fraction, and that choice swings around the target's ring from record to record
with furniture the prompt only shows in the image. Our small models answer the same pose for every
prompt, whatever 3D point the prompt gives (``python -m lab.pose_probe``; lab/LOG.md, "The base pose
ignores the point: `lab.pose_probe`, `--base-pose-label nearest`"): the label's angle is noise to
them, so they learn its mean. ``"nearest"`` teaches, from the same record's feasible
set, the reachable pose on the label's own ring (same reach fraction, so the same ``arm_reach`` and
``arm_lift``) that lies nearest the robot: for an open approach, the point on the ring on the
straight line to the target, a function of the prompt's numbers. ``"labelled"`` (the default)
keeps data_gen's answer. Records without a feasible set are left as they are.
"""

from __future__ import annotations

import dataclasses
import math

POSE_LABELS = ("labelled", "nearest")
RING_TOLERANCE_M = 0.01  # a feasible pose on the label's ring: base-to-target distance within this


def nearest_feasible_pose(label: dict) -> tuple[float, float, float] | None:
    """The reachable feasible pose (selected-view frame) on the label pose's ring nearest the robot,
    or ``None`` when the label has no feasible set or no pose on that ring."""
    feasible = label.get("feasible") or {}
    poses = feasible.get("poses_local") or []
    target, chosen = label.get("target_base"), label.get("pose_local")
    if not poses or target is None or chosen is None:
        return None
    reachable = feasible.get("reachable") or [True] * len(poses)
    ring = math.dist(target[:2], chosen[:2])
    on_ring = [
        p
        for p, ok in zip(poses, reachable)
        if ok and abs(math.dist(target[:2], p[:2]) - ring) <= RING_TOLERANCE_M
    ]
    if not on_ring:
        return None
    x, y, theta = min(on_ring, key=lambda p: (math.hypot(p[0], p[1]), p[0], p[1]))
    return float(x), float(y), float(theta)


def relabel_base_pose(record, policy: str):
    """``record`` (a ``samples.RecordText``) with its base-pose answer chosen by ``policy``."""
    from unilm_nav.engine.formats import get_format

    if policy not in POSE_LABELS:
        raise ValueError(f"base pose label policy must be one of {POSE_LABELS}, got {policy!r}")
    if policy == "labelled" or record.stage != "base_pose" or not record.label:
        return record
    pose = nearest_feasible_pose(record.label)
    if pose is None:
        return record
    fmt = get_format("base-pose")
    answer = fmt.parse(record.answer)
    x, y, theta = pose
    text = fmt.format_answer(
        dataclasses.replace(answer, x=x, y=y, theta=theta if answer.theta is not None else None)
    )
    return dataclasses.replace(record, answer=text)


__all__ = ["POSE_LABELS", "nearest_feasible_pose", "relabel_base_pose"]

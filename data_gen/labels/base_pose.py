"""The base-pose label: where the robot should stand to manipulate a target point.

Candidates (world frame, metres, radians). For each reach fraction ``f`` in ``reach_fractions``
(0.70 .. 0.80 of the arm's maximum reach, DESIGN's band, 0.75 included) the standing distance
``d_f`` is solved so that, with the base facing the target (``heading_to_face`` with the arm's
mount angle, so the target lies on the arm's line), ``robot.reach_of(target in base frame)`` is
exactly ``f * max_reach``. Bases are then put on the circle of radius ``d_f`` around the target at
``num_bearings`` evenly spaced bearings (one seeded offset). Because the heading faces the target,
the target has the same base-frame coordinates at every bearing of one ring, so IK is solved once
per ring.

Feasible: the footprint rectangle (grown by ``footprint_margin``) covers no occupied cell,
``solve_position_ik`` reaches the target within ``ik_tolerance`` inside the joint limits, and the
arm posed there touches nothing it must not (``arm_clear``: the scene with the robot in MuJoCo,
``data_gen.arm_clearance``; the labeller passes it, pure callers may leave it out).

Label: among feasible poses reachable by a collision-free path (for the robot's radius) from the
selected view's pose, the smallest key ``(|f - 0.75| in ring steps, -clearance in 5 cm steps,
path length)``: closest to 75 % reach, then the most free space around the base centre, then the
shortest drive, that ``accept`` takes (the labeller's: the drive from the leg's start and the arm's
motion from stow are collision-free, ``data_gen.motion_check``; poses it refuses are counted in the
summary's ``motion_refused``). ``arm_reach`` is the reach distance at that pose (``robot.reach_of``);
``arm_lift`` follows the engine's prompt rule (``prompts.GRIPPER_HEIGHT_RULE``): target height plus
half the object's height plus the gripper offset, so the answer matches what the prompt asks for.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from unilm_nav.engine.geometry import heading_to_face, world_pose_to_local
from unilm_nav.engine.geometry.occupancy import OccupancyGrid, footprints_collide

from .errors import LabelError


@dataclass(frozen=True)
class BasePoseConfig:
    reach_fractions: tuple[float, ...] = (0.70, 0.725, 0.75, 0.775, 0.80)
    preferred_fraction: float = 0.75
    num_bearings: int = 72
    footprint_margin: float = 0.03  # m
    ik_tolerance: float = 0.01  # m
    clearance_step: float = 0.05  # m


@dataclass(frozen=True)
class FeasibleSet:
    """Feasible base poses around ``target_world`` (N x 3 world ``(x, y, theta)``) with, per pose, its
    reach fraction and reach (m), and the clearance (m) at its centre; ``counts`` says how many
    candidates each check kept; ``ik`` maps a ring's fraction to ``(joint names, q)``."""

    target_world: tuple[float, float, float]
    poses: np.ndarray
    fraction: np.ndarray
    reach: np.ndarray
    clearance: np.ndarray
    counts: dict[str, int]
    ik: dict[float, tuple[tuple[str, ...], tuple[float, ...]]] = field(default_factory=dict)
    arm_blockers: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.poses)

    def summary(self) -> dict:
        return {
            "counts": dict(self.counts),
            "arm_blockers": dict(sorted(self.arm_blockers.items())),
            "per_fraction": {
                f"{f:.3f}": int((self.fraction == f).sum()) for f in sorted(set(self.fraction.tolist()))
            },
            "poses_world": np.round(self.poses, 3).tolist(),
        }


@dataclass(frozen=True)
class BasePoseLabel:
    """The labelled pose: ``pose_world`` and ``pose_local`` (in the selected view's base frame, what the
    model answers), ``arm_reach``/``arm_lift`` (m), its reach fraction, clearance (m) and path length
    from the selected view (m), the IK solution, and the feasible set's summary."""

    pose_world: tuple[float, float, float]
    pose_local: tuple[float, float, float]
    arm_reach: float
    arm_lift: float
    reach_fraction: float
    clearance: float
    path_length: float
    joint_names: tuple[str, ...]
    q: tuple[float, ...]
    feasible: dict

    def to_dict(self) -> dict:
        import dataclasses

        return dataclasses.asdict(self)


@functools.lru_cache(maxsize=4096)
def standing_distance(robot, fraction: float, target_height: float) -> float | None:
    """Distance (m) from the base origin to the target, measured along the arm's direction, at which
    the target is at ``fraction`` of max reach; None if no distance gives that reach (a serial
    arm's shoulder too far above or below the target)."""
    direction = np.asarray(robot.arm.direction)
    shoulder = np.asarray(robot.arm.shoulder, dtype=np.float64)

    def reach(d: float) -> float:
        p = d * direction
        p[2] = target_height
        return robot.reach_of(p)

    wanted = fraction * robot.arm.max_reach
    lo = float(shoulder @ direction)
    hi = lo + 2.0 * robot.arm.max_reach + 1.0
    if reach(lo) > wanted:
        return None
    for _ in range(40):  # 2 m / 2^40: far below a millimetre
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if reach(mid) < wanted else (lo, mid)
    return 0.5 * (lo + hi)


@functools.lru_cache(maxsize=4096)
def ring_reachable(robot, fraction: float, target_height: float, tolerance: float) -> tuple | None:
    """``(standing distance, joint names, q)`` of the ring at ``fraction`` of max reach for a target at
    ``target_height`` m (the same for every bearing, since the base faces the target), or None
    when no distance gives that reach or IK cannot reach it within ``tolerance`` m."""
    from unilm_nav.engine.geometry.ik import solve_position_ik

    d = standing_distance(robot, fraction, target_height)
    if d is None:
        return None
    target_base = d * np.asarray(robot.arm.direction)
    target_base[2] = target_height
    solution = solve_position_ik(robot, target_base, tolerance_m=tolerance)
    return (d, solution.joint_names, tuple(round(q, 5) for q in solution.q)) if solution.success else None


def feasible_base_poses(
    robot,
    grid: OccupancyGrid,
    clearance: np.ndarray,
    target_world,
    rng: np.random.Generator,
    cfg: BasePoseConfig = BasePoseConfig(),
    arm_clear=None,
) -> FeasibleSet:
    """All feasible poses (module docstring) around ``target_world`` (m); ``clearance`` is
    ``navigation.clearance_map(grid)``. IK is solved per ring at the target height rounded to 0.1 mm
    (cached across calls). ``arm_clear(ring_poses, target_base)``, if given, returns per pose (N x 3
    world) the entity the arm runs into or None, for the target at ``target_base`` (m) in every
    pose's base frame (the same on one ring)."""
    target = np.asarray(target_world, dtype=np.float64).reshape(3)
    height = round(float(target[2]), 4)
    offset = float(rng.uniform(0.0, 2.0 * math.pi / cfg.num_bearings))
    bearings = offset + np.arange(cfg.num_bearings) * (2.0 * math.pi / cfg.num_bearings)
    poses, fractions, reaches = [], [], []
    counts = {"sampled": 0, "collision_free": 0, "ik_feasible": 0}
    if arm_clear is not None:
        counts["arm_clear"] = 0
    ik, blockers = {}, {}
    for fraction in cfg.reach_fractions:
        d = standing_distance(robot, float(fraction), height)
        if d is None:
            continue
        xy = target[:2] - d * np.stack([np.cos(bearings), np.sin(bearings)], axis=1)
        thetas = np.array([heading_to_face(p, target[:2], robot.arm.mount_angle) for p in xy])
        ring = np.column_stack([xy, thetas])
        counts["sampled"] += len(ring)
        free = ~footprints_collide(
            grid,
            ring,
            robot.footprint_length,
            robot.footprint_width,
            cfg.footprint_margin,
            outside_occupied=True,
        )
        counts["collision_free"] += int(free.sum())
        if not free.any():
            continue
        solution = ring_reachable(robot, float(fraction), height, cfg.ik_tolerance)
        if solution is None:
            continue
        counts["ik_feasible"] += int(free.sum())
        target_base = d * np.asarray(robot.arm.direction)
        target_base[2] = target[2]
        if arm_clear is not None:
            indices = np.flatnonzero(free)
            for i, hit in zip(indices, arm_clear(ring[indices], target_base)):
                if hit is not None:
                    free[i] = False
                    blockers[hit] = blockers.get(hit, 0) + 1
            counts["arm_clear"] += int(free.sum())
            if not free.any():
                continue
        ik[float(fraction)] = solution[1:]
        poses.append(ring[free])
        fractions.append(np.full(int(free.sum()), float(fraction)))
        reaches.append(np.full(int(free.sum()), robot.reach_of(target_base)))
    if poses:
        all_poses = np.concatenate(poses)
        rows, cols = grid.cells_of(all_poses[:, :2])
        centre_clearance = clearance[rows, cols].astype(np.float64)
    else:
        all_poses, centre_clearance = np.zeros((0, 3)), np.zeros(0)
    return FeasibleSet(
        target_world=tuple(float(v) for v in target),
        poses=all_poses,
        fraction=np.concatenate(fractions) if fractions else np.zeros(0),
        reach=np.concatenate(reaches) if reaches else np.zeros(0),
        clearance=centre_clearance,
        counts=counts,
        ik=ik,
        arm_blockers=blockers,
    )


def choose_base_pose(
    robot,
    feasible: FeasibleSet,
    grid: OccupancyGrid,
    path_field: np.ndarray,
    T_world_base_view: np.ndarray,
    object_half_height: float,
    cfg: BasePoseConfig = BasePoseConfig(),
    accept=None,
) -> BasePoseLabel:
    """The label among ``feasible`` (module docstring); ``path_field`` is
    ``navigation.path_length_field`` from the selected view's pose; ``accept(pose_world)``, if given,
    returns None for a pose it takes, else a short reason. The label's ``feasible`` summary lists the
    set in world and selected-view frames with a reachable flag per pose (for scoring a predicted pose
    against it). Raises ``LabelError``."""
    if len(feasible) == 0:
        raise LabelError("no_feasible_base_pose", f"counts {feasible.counts}")
    rows, cols = grid.cells_of(feasible.poses[:, :2])
    lengths = path_field[rows, cols]
    reachable = np.isfinite(lengths)
    if not reachable.any():
        raise LabelError(
            "base_pose_unreachable", f"{len(feasible)} feasible poses, none reachable from the view"
        )
    step = (
        min(abs(a - b) for a, b in zip(cfg.reach_fractions, cfg.reach_fractions[1:]))
        if len(cfg.reach_fractions) > 1
        else 1.0
    )
    keys = [
        (
            round(abs(feasible.fraction[i] - cfg.preferred_fraction) / step),
            -math.floor(feasible.clearance[i] / cfg.clearance_step + 1e-9),
            float(lengths[i]),
            i,
        )
        for i in np.flatnonzero(reachable)
    ]
    best, refused = None, {}
    for key in sorted(keys):
        reason = None if accept is None else accept(feasible.poses[key[3]])
        if reason is None:
            best = key[3]
            break
        refused[reason] = refused.get(reason, 0) + 1
    if best is None:
        raise LabelError(
            "base_pose_motion_blocked", f"{len(keys)} reachable feasible poses, every one refused: {refused}"
        )
    x, y, theta = (float(v) for v in feasible.poses[best])
    local = world_pose_to_local(T_world_base_view, x, y, theta)
    names, q = feasible.ik[float(feasible.fraction[best])]
    summary = feasible.summary()
    summary["counts"]["reachable"] = int(reachable.sum())
    summary["poses_local"] = [  # the feasible set in the frame the model answers in
        [round(v, 3) for v in world_pose_to_local(T_world_base_view, *p)] for p in feasible.poses.tolist()
    ]
    summary["reachable"] = reachable.tolist()
    summary["motion_refused"] = dict(sorted(refused.items()))
    return BasePoseLabel(
        pose_world=(x, y, theta),
        pose_local=tuple(float(v) for v in local),
        arm_reach=float(feasible.reach[best]),
        arm_lift=float(feasible.target_world[2] + object_half_height + robot.arm.gripper_offset),
        reach_fraction=float(feasible.fraction[best]),
        clearance=float(feasible.clearance[best]),
        path_length=float(lengths[best]),
        joint_names=tuple(names),
        q=tuple(q),
        feasible=summary,
    )

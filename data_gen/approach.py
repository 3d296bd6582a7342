"""The object-navigation end state, as geometry: which target, where the robot starts, the path it
drove and the K base poses it remembered views from. Pure numpy on ``SceneInfo``; no rendering.

- Target. Pick: an object standing on a receptacle whose words ("red mug") name nothing else in the
  scene. Place: a receptacle whose top is below the robot's camera (else no view shows the top),
  plus an object the robot holds (a catalog category and colour that is not in the scene). Targets
  are tried in a seeded order; one is kept only if some base pose it can be manipulated from
  (``standing_poses``) is connected to a start, so rendering is not spent on hopeless targets.
- Start: a traversable cell ``start_distance`` m (xy) from the target point; path end: a
  traversable cell ``end_distance`` m from it, reachable from the start; the path is
  ``navigation.plan_path`` for the robot's ``agent_radius``.
- Views: K base poses on the last ``views_span`` m of the path, oldest first, the last at the end.
  Headings point at the target plus noise (``heading_noise`` rad std) and, with
  ``wide_turn_probability``, an extra turn of ``wide_turn`` rad, so the target sometimes sits at the
  image border or outside it and the last view is not always the best.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import navigation
from .labels.base_pose import BasePoseConfig, feasible_base_poses
from .labels.errors import LabelError
from .labels.reachability import quick_reachable
from .navigation import Path


@dataclass(frozen=True)
class ApproachConfig:
    num_views: int = 5
    start_distance: tuple[float, float] = (2.0, 4.0)  # m
    end_distance: tuple[float, float] = (1.0, 2.0)  # m
    views_span: float = 1.6  # m of path the K views cover
    heading_noise: float = 0.08  # rad, std
    wide_turn_probability: float = 0.3
    wide_turn: tuple[float, float] = (0.2, 0.45)  # rad
    grid_resolution: float = 0.05  # m per occupancy cell
    max_targets: int = 12  # targets tried before the scene is rejected
    surface_below_camera: float = 0.1  # m: a place surface must be this far below the camera
    max_starts: int = 4  # starts tried per target


@dataclass(frozen=True)
class Target:
    """``kind`` pick | place; ``entity`` the object (pick) or receptacle (place) name in the scene;
    ``receptacle`` the receptacle's name; ``*_words`` how the task names them; ``point`` the
    target's centre (m, world: the object's centre, or the surface centre at its height) that the
    start and end distances are measured from; ``reference_points`` where the arm may have to reach
    before the affordance pixel is known (the object's centre; a grid 0.1 m apart over the surface
    inset by the place margin), used for the standing-pose checks; ``held_radius`` and
    ``object_half_height`` (m) of the object to place (its bounding circle) or pick."""

    kind: str
    entity: str
    receptacle: str
    object_words: str
    receptacle_words: str
    point: tuple[float, float, float]
    held_radius: float
    object_half_height: float
    reference_points: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True)
class Approach:
    """The chosen target, the start (x, y) m, the driven path and the K view base poses (x, y, theta)."""

    target: Target
    start: tuple[float, float]
    path: Path
    view_poses: tuple[tuple[float, float, float], ...]


def object_words(colour: str, category: str) -> str:
    """How a task names a thing: "red mug", but "orange" for an orange orange."""
    words = category.replace("_", " ")
    return words if colour == words else f"{colour} {words}"


def receptacle_words(info, receptacle) -> str:
    """How a task names a receptacle: "table", or "oak table" when the scene has two tables."""
    words = receptacle.category.replace("_", " ")
    twins = [r for r in info.receptacles if r.category == receptacle.category]
    return f"{receptacle.colour} {words}" if len(twins) > 1 else words


def _pick_targets(info) -> list[Target]:
    names = [object_words(e.colour, e.category) for e in info.objects + info.anchors]
    targets = []
    for obj in info.objects:
        words = object_words(obj.colour, obj.category)
        if obj.support in (None, "floor") or names.count(words) != 1:
            continue
        receptacle = info.entity(obj.support)
        centre = tuple(float(v) for v in obj.position)
        targets.append(
            Target(
                "pick",
                obj.name,
                receptacle.name,
                words,
                receptacle_words(info, receptacle),
                centre,
                0.0,
                float(obj.half_extents[2]),
                (centre,),
            )
        )
    return targets


def draw_held_object(info, rng: np.random.Generator):
    """``(kind, colour, shape)`` of an object the robot holds, of a colour and category not in the scene.

    Public because executing a place (``eval.held_object``) rebuilds the very object the episode drew:
    it replays this function on the same generator stream instead of mirroring its draws."""
    from .scenes import get_family
    from .scenes.catalog import objects_for

    kinds = objects_for(get_family(info.family).rooms)
    present = {object_words(e.colour, e.category) for e in info.objects + info.anchors}
    for _ in range(20):
        kind = kinds[int(rng.integers(len(kinds)))]
        colour = str(rng.choice(kind.colours))
        if object_words(colour, kind.category) not in present:
            return kind, colour, kind.build(rng, colour)
    raise LabelError("no_held_object", "every sampled object is already in the scene")


def _held_object(info, rng: np.random.Generator) -> tuple[str, float, float]:
    """Words, bounding radius and half height (m) of an object the robot holds, not in the scene."""
    kind, colour, shape = draw_held_object(info, rng)
    return object_words(colour, kind.category), float(shape.radius_xy), float(shape.half_extents[2])


def _place_targets(
    info, rng: np.random.Generator, inset_margin: float = 0.05, spacing: float = 0.1
) -> list[Target]:
    targets = []
    for receptacle in info.receptacles:
        surface = receptacle.surface
        words, radius, half_height = _held_object(info, rng)
        point = (float(surface.rect.centre[0]), float(surface.rect.centre[1]), float(surface.height))
        inset = np.maximum(np.asarray(surface.half_size) - max(inset_margin, radius + 0.01), 0.0)
        a, b = (np.linspace(-h, h, max(1, int(np.ceil(2 * h / spacing)) + 1)) for h in inset)
        local = np.stack(np.meshgrid(a, b, indexing="ij"), axis=-1).reshape(-1, 2)
        xy = local @ np.array(
            [[np.cos(surface.yaw), np.sin(surface.yaw)], [-np.sin(surface.yaw), np.cos(surface.yaw)]]
        )
        xy += np.asarray(surface.rect.centre)
        references = tuple((float(x), float(y), float(surface.height)) for x, y in xy)
        targets.append(
            Target(
                "place",
                receptacle.name,
                receptacle.name,
                words,
                receptacle_words(info, receptacle),
                point,
                radius,
                half_height,
                references,
            )
        )
    return targets


def standing_poses(
    robot, grid, clearance, target: Target, rng, cfg: BasePoseConfig | None = None
) -> np.ndarray:
    """Base poses (N x 3 world) the robot can drive to (centre traversable for its radius) and
    manipulate from. Pick: the feasible poses of the object's centre. Place: the poses
    ``quick_reachable`` finds for the surface's reference points (conservative)."""
    cfg = cfg or BasePoseConfig()
    if target.kind == "pick":
        feasible = feasible_base_poses(robot, grid, clearance, target.reference_points[0], rng, cfg)
        return feasible.poses[feasible.clearance >= robot.agent_radius]
    _, poses = quick_reachable(robot, grid, clearance, np.asarray(target.reference_points), rng, cfg)
    return poses


def target_candidates(info, kind: str, robot, rng, cfg: ApproachConfig | None = None) -> list[Target]:
    """The scene's targets of ``kind`` in a seeded order. Place targets need a top surface at least
    ``surface_below_camera`` m below the robot's camera, or no view could show the surface."""
    cfg = cfg or ApproachConfig()
    if kind == "pick":
        candidates = _pick_targets(info)
    else:
        camera_z = float(robot.T_base_cam()[2, 3])
        candidates = [
            t for t in _place_targets(info, rng) if t.point[2] <= camera_z - cfg.surface_below_camera
        ]
    return [candidates[int(i)] for i in rng.permutation(len(candidates))]


def _cells_in_ring(grid, free: np.ndarray, centre, lo: float, hi: float) -> np.ndarray:
    xs, ys = grid.cell_centres()
    d = np.hypot(xs[None, :] - centre[0], ys[:, None] - centre[1])
    rows, cols = np.nonzero(free & (d >= lo) & (d <= hi))
    return np.stack([xs[cols], ys[rows]], axis=1)


def view_poses_along(
    path: Path, target_xy, rng, cfg: ApproachConfig
) -> tuple[tuple[float, float, float], ...]:
    """K poses on the last ``views_span`` m of ``path`` (module docstring), oldest first."""
    k = cfg.num_views
    span = min(cfg.views_span, path.length)
    spacing = span / max(k - 1, 1)
    poses = []
    for i in range(k):
        s = path.length - span + i * spacing
        if 0 < i < k - 1:
            s += float(rng.uniform(-0.25, 0.25)) * spacing
        xy, _ = path.point_at(s)
        bearing = math.atan2(target_xy[1] - xy[1], target_xy[0] - xy[0])
        turn = float(rng.normal(0.0, cfg.heading_noise))
        if rng.random() < cfg.wide_turn_probability:
            turn += float(rng.choice([-1.0, 1.0]) * rng.uniform(*cfg.wide_turn))
        heading = math.atan2(math.sin(bearing + turn), math.cos(bearing + turn))
        poses.append((float(xy[0]), float(xy[1]), heading))
    return tuple(poses)


def _approach_to(target, robot, grid, clearance, standing, rng, cfg: ApproachConfig) -> Approach | None:
    """A start, path and views for ``target``, or None if no start reaches both the end ring and a
    standing pose (``standing``, N x 3)."""
    free = clearance >= robot.agent_radius
    centre = np.asarray(target.point[:2])
    starts = _cells_in_ring(grid, free, centre, *cfg.start_distance)
    ends = _cells_in_ring(grid, free, centre, *cfg.end_distance)
    if len(starts) == 0 or len(ends) == 0:
        return None
    for i in rng.permutation(len(starts))[: cfg.max_starts]:
        start = starts[int(i)]
        field = navigation.path_length_field(grid, start[None], robot.agent_radius)
        rows, cols = grid.cells_of(standing[:, :2])
        if not np.isfinite(field[rows, cols]).any():
            continue
        rows, cols = grid.cells_of(ends)
        reachable = ends[np.isfinite(field[rows, cols])]
        if len(reachable) == 0:
            continue
        end = reachable[int(rng.integers(len(reachable)))]
        path = navigation.plan_path(grid, start, end, robot.agent_radius)
        return Approach(
            target, (float(start[0]), float(start[1])), path, view_poses_along(path, centre, rng, cfg)
        )
    return None


def plan_approach(info, kind: str, robot, rng: np.random.Generator, cfg: ApproachConfig = ApproachConfig()):
    """Target, start, path and view poses for one episode; returns ``(approach, grid, clearance)``.
    Targets are tried in a seeded order until one has a standing pose connected to a start 2-4 m
    away and to the end ring; raises ``LabelError`` when none does."""
    from .scenes import occupancy_grid

    grid = occupancy_grid(info, cfg.grid_resolution)
    clearance = navigation.clearance_map(grid)
    candidates = target_candidates(info, kind, robot, rng, cfg)
    if not candidates:
        raise LabelError("no_target", f"the scene has no {kind} target")
    reasons = []
    for target in candidates[: cfg.max_targets]:
        standing = standing_poses(robot, grid, clearance, target, rng)
        if len(standing) == 0:
            reasons.append("no_standing_pose")
            continue
        approach = _approach_to(target, robot, grid, clearance, standing, rng, cfg)
        if approach is not None:
            return approach, grid, clearance
        reasons.append("no_path")
    reason = "no_standing_pose" if all(r == "no_standing_pose" for r in reasons) else "no_path"
    raise LabelError(reason, f"{len(reasons)} {kind} targets tried: {reasons}")

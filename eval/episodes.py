"""Benchmark episodes regenerated from an ``EpisodeSpec`` with the episode generator (``data_gen``).

A spec names ``(family, base_seed, slot index, robot, task)``. Not every scene has a labellable
episode of every kind (a B2+Z1 cannot stand next to some shelves), so slot ``i`` tries the scenes
``i * ATTEMPT_STRIDE + a`` for ``a = 0, 1, ...`` and keeps the first whose episode labels; which
attempts were rejected, and why, is recorded. The scene's and each leg's randomness are fixed by
``(base_seed, scene index, task)`` exactly as ``data_gen.scene_job.labelled_episodes`` draws them, so
an episode is the same on every machine and in every worker.

Legs. ``pick`` and ``place`` episodes have one leg; ``pick_and_place`` has two: the pick, then a
place leg built as a place episode of the same scene in which the robot holds the object it picked
(parked outside the room, off the receptacle it came from): scripted navigation drives from the
pick's labelled standing pose to 1-2 m from another receptacle (``data_gen.navigation`` planner,
``approach.view_poses_along`` views), renders those views and labels them. The place leg depends
only on the scene, never on the method, so both legs go to the method in one batch; execution
chains them (``execute``). Place instructions: plain cells use "on the <receptacle>" only, relational
cells any relation but plain (attempts that end in the plain fallback are rejected).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from .splits import ATTEMPT_STRIDE, EpisodeSpec

CHAINED_PLACE_CODE = 3  # the place leg's rng stream: data_gen uses 1 (pick) and 2 (place)
PLAIN_RELATIONS = (("on", 1.0),)
RELATIONAL_RELATIONS = (("anchor", 0.55), ("corner", 0.45))


def _approach_config():
    from unilm_nav.data_gen.approach import ApproachConfig

    return ApproachConfig()


def _label_config():
    from unilm_nav.data_gen.labelling import LabelConfig

    return LabelConfig()


@dataclass(frozen=True)
class EpisodeSettings:
    """How benchmark episodes are rendered and labelled; part of a run's resolved config, since it
    changes the episodes (a different ``image_scale`` labels a different pixel)."""

    image_scale: float = 1.0
    point_format: str = "qwen3-vl"  # the label pixel is quantised through this answer format
    max_attempts: int = 16
    shadow_size: int = 1024
    msaa_samples: int = 4
    approach: object = field(default_factory=_approach_config)
    labels: object = field(default_factory=_label_config)

    def __post_init__(self) -> None:
        if not 1 <= self.max_attempts <= ATTEMPT_STRIDE:
            raise ValueError(
                f"EpisodeSettings.max_attempts must be in 1..{ATTEMPT_STRIDE}, got {self.max_attempts}"
            )
        if not 0 < self.image_scale <= 1:
            raise ValueError(f"EpisodeSettings.image_scale must be in (0, 1], got {self.image_scale}")

    def render_config(self):
        from unilm_nav.data_gen.episodes import RenderConfig

        return RenderConfig(self.image_scale, self.shadow_size, self.msaa_samples)

    def to_dict(self) -> dict:
        import json

        return json.loads(json.dumps(dataclasses.asdict(self)))


class EpisodeUnavailable(RuntimeError):
    """No attempt of a spec produced a labelled episode; ``rejected`` lists ``index: reason``."""

    def __init__(self, key: str, rejected: list[str]):
        self.key, self.rejected = key, list(rejected)
        super().__init__(f"benchmark episode {key}: every scene attempt was rejected ({'; '.join(rejected)})")


@dataclass
class Leg:
    """One manipulation leg: the labelled episode the method sees, the scene execution runs in
    (place: with the held object), the object and receptacle names and the leg's id (its request ids)."""

    kind: str
    labelled: object  # data_gen.labelling.LabelledEpisode, with episode_id = leg_id
    scene: object  # data_gen.scenes.Scene
    object_name: str
    receptacle_name: str
    leg_id: str

    @property
    def episode(self):
        return self.labelled.episode

    @property
    def labels(self):
        return self.labelled.labels

    @property
    def rendered(self):
        return self.labelled.rendered

    @property
    def start_pose(self) -> tuple[float, float, float]:
        """Where the robot stands when the method starts: the last view's base pose (world)."""
        return tuple(self.rendered.approach.view_poses[-1])


@dataclass
class BenchmarkEpisode:
    spec: EpisodeSpec
    scene_index: int
    legs: tuple[Leg, ...]
    rejected: tuple[str, ...] = ()


def _with_id(labelled, leg_id: str):
    return dataclasses.replace(labelled, episode=dataclasses.replace(labelled.episode, episode_id=leg_id))


def _labels_for(settings: EpisodeSettings, relational: bool):
    return dataclasses.replace(
        settings.labels, relation_weights=RELATIONAL_RELATIONS if relational else PLAIN_RELATIONS
    )


def _place_target(info, receptacle, words: str, radius: float, half_height: float, spacing: float = 0.1):
    """An ``approach.Target`` for placing a held object of ``radius``/``half_height`` (m) on
    ``receptacle``; reference points as ``approach._place_targets`` lays them."""
    from unilm_nav.data_gen.approach import Target, receptacle_words

    surface = receptacle.surface
    inset = np.maximum(np.asarray(surface.half_size) - max(0.05, radius + 0.01), 0.0)
    a, b = (np.linspace(-h, h, max(1, int(np.ceil(2 * h / spacing)) + 1)) for h in inset)
    local = np.stack(np.meshgrid(a, b, indexing="ij"), axis=-1).reshape(-1, 2)
    c, s = math.cos(surface.yaw), math.sin(surface.yaw)
    xy = local @ np.array([[c, s], [-s, c]]) + np.asarray(surface.rect.centre)
    point = (float(surface.rect.centre[0]), float(surface.rect.centre[1]), float(surface.height))
    references = tuple((float(x), float(y), float(surface.height)) for x, y in xy)
    return Target(
        "place",
        receptacle.name,
        receptacle.name,
        words,
        receptacle_words(info, receptacle),
        point,
        float(radius),
        float(half_height),
        references,
    )


def receptacle_approach(info, robot, grid, clearance, start_xy, held, exclude: str, rng, cfg):
    """Scripted navigation for the chained place leg: a receptacle other than ``exclude`` with a
    standing pose reachable from ``start_xy``, and the path from there to 1-2 m of it (``cfg``'s end
    ring) with its K view poses. Raises ``LabelError`` when no receptacle qualifies."""
    from unilm_nav.data_gen import navigation
    from unilm_nav.data_gen.approach import Approach, object_words, standing_poses, view_poses_along
    from unilm_nav.data_gen.labels.errors import LabelError

    camera_z = float(robot.T_base_cam()[2, 3])
    receptacles = [
        r
        for r in info.receptacles
        if r.name != exclude and r.surface.height <= camera_z - cfg.surface_below_camera
    ]
    start = np.asarray(start_xy, dtype=np.float64)
    reach_field = navigation.path_length_field(grid, start[None], robot.agent_radius)
    xs, ys = grid.cell_centres()
    free = (clearance >= robot.agent_radius) & np.isfinite(reach_field)
    radius, half = float(np.hypot(*held.half_extents[:2])), float(held.half_extents[2])
    words = object_words(held.colour, held.category)
    for i in rng.permutation(len(receptacles))[: cfg.max_targets]:
        target = _place_target(info, receptacles[int(i)], words, radius, half)
        standing = standing_poses(robot, grid, clearance, target, rng)
        if len(standing) == 0 or not np.isfinite(reach_field[grid.cells_of(standing[:, :2])]).any():
            continue
        d = np.hypot(xs[None, :] - target.point[0], ys[:, None] - target.point[1])
        rows, cols = np.nonzero(free & (d >= cfg.end_distance[0]) & (d <= cfg.end_distance[1]))
        if len(rows) == 0:
            continue
        j = int(rng.integers(len(rows)))
        end = np.array([xs[cols[j]], ys[rows[j]]])
        path = navigation.plan_path(grid, start, end, robot.agent_radius)
        views = view_poses_along(path, np.asarray(target.point[:2]), rng, cfg)
        return Approach(target, (float(start[0]), float(start[1])), path, views)
    raise LabelError(
        "no_place_receptacle", f"no receptacle besides {exclude} is reachable from the pick pose"
    )


def _legs(spec: EpisodeSpec, scene, index: int, robot, renderer, intrinsics, settings: EpisodeSettings):
    from unilm_nav.data_gen.approach import plan_approach
    from unilm_nav.data_gen.episodes import render_episode
    from unilm_nav.data_gen.labelling import label_episode
    from unilm_nav.data_gen.labels.errors import LabelError
    from unilm_nav.data_gen.scene_job import episode_rng

    from .held_object import park_entity, with_held_object

    fmt, seed = settings.point_format, spec.base_seed
    first = "place" if spec.kind == "place" else "pick"
    rng = episode_rng(seed, index, first)
    approach, grid, clearance = plan_approach(scene.info, first, robot, rng, settings.approach)
    rendered = render_episode(scene, robot, approach, grid, clearance, renderer, intrinsics)
    labels_cfg = _labels_for(settings, spec.relational) if first == "place" else settings.labels
    labelled = label_episode(rendered, robot, fmt, rng, labels_cfg, scene=scene)
    target = approach.target
    if first == "place":
        relation = labelled.labels.relation
        if spec.relational and (relation is None or relation.kind == "on"):
            raise LabelError("not_relational", "no relational instruction has a valid place region")
        exec_scene, held = with_held_object(scene, target, seed, index)
        return (
            Leg(
                "place",
                _with_id(labelled, f"{spec.key}/place"),
                exec_scene,
                held,
                target.receptacle,
                f"{spec.key}/place",
            ),
        )
    pick = Leg(
        "pick",
        _with_id(labelled, f"{spec.key}/pick"),
        scene,
        target.entity,
        target.receptacle,
        f"{spec.key}/pick",
    )
    if spec.kind == "pick":
        return (pick,)
    carried = park_entity(scene, target.entity)
    chain_rng = np.random.default_rng([int(seed), int(index), CHAINED_PLACE_CODE])
    start = labelled.labels.base_pose.pose_world[:2]
    leg_approach = receptacle_approach(
        carried.info,
        robot,
        grid,
        clearance,
        start,
        carried.info.entity(target.entity),
        target.receptacle,
        chain_rng,
        settings.approach,
    )
    leg_rendered = render_episode(carried, robot, leg_approach, grid, clearance, renderer, intrinsics)
    leg_labelled = label_episode(
        leg_rendered, robot, fmt, chain_rng, _labels_for(settings, False), scene=carried
    )
    place = Leg(
        "place",
        _with_id(leg_labelled, f"{spec.key}/place"),
        carried,
        target.entity,
        leg_approach.target.receptacle,
        f"{spec.key}/place",
    )
    return (pick, place)


class _LazyRenderer:
    """A ``SceneRenderer`` made on the first ``render`` call: most rejected attempts never render."""

    def __init__(self, make):
        self._make, self._renderer = make, None

    def render(self, *args, **kwargs):
        if self._renderer is None:
            self._renderer = self._make()
        return self._renderer.render(*args, **kwargs)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def regenerate(spec: EpisodeSpec, settings: EpisodeSettings = EpisodeSettings()) -> BenchmarkEpisode:
    """The benchmark episode of ``spec`` (module docstring); raises ``EpisodeUnavailable``."""
    from unilm_nav.data_gen.episodes import camera_intrinsics, make_renderer
    from unilm_nav.data_gen.labels.errors import LabelError
    from unilm_nav.data_gen.scenes import build_scene
    from unilm_nav.engine.robots import get_robot

    robot = get_robot(spec.robot)
    intrinsics = camera_intrinsics(robot, settings.image_scale)
    rejected = []
    for attempt in range(settings.max_attempts):
        index = spec.index * ATTEMPT_STRIDE + attempt
        scene = build_scene(spec.family, spec.base_seed, index)
        renderer = _LazyRenderer(
            lambda model=scene.model: make_renderer(model, intrinsics, settings.render_config())
        )
        try:
            legs = _legs(spec, scene, index, robot, renderer, intrinsics, settings)
        except LabelError as error:
            rejected.append(f"{index}: {error.reason}")
            continue
        finally:
            renderer.close()
        return BenchmarkEpisode(spec, index, legs, tuple(rejected))
    raise EpisodeUnavailable(spec.key, rejected)

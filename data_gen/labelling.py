"""Label one rendered episode end to end, in the order the pipeline will use the labels.

1. View selection (``labels.view``): evidence per view from the segmentation, the unoccluded count
   and path lengths to the feasible poses of the target's reference points (``approach.Target``).
2. Place only: the instruction's relation (``labels.relations``), tried in a seeded order over
   plain / anchor relations / corners until one has a valid place region in the best view.
3. Affordance (``labels.affordance``) in the best view, then *quantised through the answer
   format*: the label pixel is what ``parse(format_answer(pixel))`` gives back, since that is the
   pixel the pipeline acts on when the model answers exactly the label. It is re-checked (on the
   target; on the surface, inside the margin, in the relation) after quantisation and lifting.
4. Lifting as the pipeline does (``lift_pixel_to_base_frame`` with its depth window), then the
   base pose (``labels.base_pose``) for that lifted point, reachable from the best view, with the
   robot posed by IK clear of the scene (``arm_clearance``: pick may touch only the target; place is
   checked at the release point above the surface, the held object too), and then held to the
   scorer's own collision checks (``motion_check.LegChecks``, built from the target as the scorer
   builds it): the drive from the leg's start (the last view's pose) swept in MuJoCo and the arm's
   motion from stow, so the oracle succeeds on every labelled leg by construction. A draw whose point
   has no such pose is redrawn (``draws`` times, then the next relation).

Arrays and metadata in, frozen labels out; randomness only from the given generator. The one
simulator query is the robot–scene check, on a copy of the scene with the robot added (``scene``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from unilm_nav.engine.episode import Episode, Task
from unilm_nav.engine.formats import GroundingAnswer, ImageGeometry, PixelPoint, get_format
from unilm_nav.engine.geometry import lift_pixel_to_base_frame, transform_point

from . import navigation
from .approach import standing_poses
from .arm_clearance import ArmClearanceConfig
from .episodes import RenderedEpisode
from .evidence import relation_order, view_evidence
from .grasp_surface import grasp_on_object
from .labels.affordance import AffordanceConfig, AffordanceLabel, pick_affordance, place_affordance
from .labels.base_pose import (
    BasePoseConfig,
    BasePoseLabel,
    choose_base_pose,
    feasible_base_poses,
)
from .labels.errors import LabelError
from .labels.reachability import quick_reachable
from .labels.relations import PlacementRelation
from .labels.view import ViewLabel, ViewLabelConfig, view_label
from .motion_check import LegChecks
from .point_formats import image_geometry


@dataclass(frozen=True)
class LabelConfig:
    view: ViewLabelConfig = field(default_factory=ViewLabelConfig)
    affordance: AffordanceConfig = field(default_factory=AffordanceConfig)
    base_pose: BasePoseConfig = field(default_factory=BasePoseConfig)
    relation_weights: tuple[tuple[str, float], ...] = (("on", 0.3), ("anchor", 0.4), ("corner", 0.3))
    max_relations: int = 6  # relations tried before falling back to the plain instruction
    depth_window: int = 5  # the pipeline's PipelineConfig.depth_window
    draws: int = 3  # affordance draws tried when quantisation moves the pixel off its region
    arm_clearance: ArmClearanceConfig | None = field(default_factory=ArmClearanceConfig)  # None: unchecked


@dataclass(frozen=True)
class EpisodeLabels:
    """All labels of one episode. ``pixel`` is the quantised affordance pixel in the best view
    (``affordance`` holds the raw draw and its region); ``answer_text`` writes it in ``point_format``
    for ``geometry``; ``target_base`` is its lift in the best view's base frame, ``target_world`` in
    the world (m)."""

    task: Task
    view: ViewLabel
    affordance: AffordanceLabel
    relation: PlacementRelation | None
    point_format: str
    geometry: ImageGeometry
    pixel: tuple[float, float]
    answer_text: str
    target_base: tuple[float, float, float]
    target_world: tuple[float, float, float]
    base_pose: BasePoseLabel

    def to_dict(self) -> dict:
        return {
            "task": dict(vars(self.task)),
            "view": self.view.to_dict(),
            "affordance": {
                **self.affordance.to_dict(),
                "pixel": list(self.pixel),
                "answer_text": self.answer_text,
                "point_format": self.point_format,
                "geometry": dict(vars(self.geometry)),
            },
            "relation": None if self.relation is None else self.relation.to_dict(),
            "target_base": list(self.target_base),
            "target_world": list(self.target_world),
            "base_pose": self.base_pose.to_dict(),
        }


@dataclass(frozen=True)
class LabelledEpisode:
    episode: Episode
    labels: EpisodeLabels
    rendered: RenderedEpisode


def _quantise(
    fmt, geometry: ImageGeometry, u: float, v: float, words: str
) -> tuple[str, tuple[float, float]]:
    text = fmt.format_answer(GroundingAnswer(points=(PixelPoint(u, v),), boxes=(), labels=(words,)), geometry)
    point = fmt.parse(text, geometry).target_point()
    return text, (float(point.u), float(point.v))


def _place_point_ok(rendered, relation, target, point_world, margin: float, cfg: LabelConfig) -> bool:
    info = rendered.info
    surface = info.entity(target.receptacle).surface
    p = np.asarray(point_world)
    local = np.abs(surface.rect.to_local(p[None, :2]))[0]
    on_surface = abs(p[2] - surface.height) <= cfg.affordance.surface_z_tolerance
    inside = (
        local[0] <= surface.half_size[0] - margin + 1e-6 and local[1] <= surface.half_size[1] - margin + 1e-6
    )
    return bool(on_surface and inside and relation.holds(p[None, :2])[0])


def _lift(obs, pixel, cfg: LabelConfig) -> tuple[np.ndarray, np.ndarray]:
    """``pixel`` lifted as the pipeline lifts it: ``(in the view's base frame, in the world)``."""
    target_base = lift_pixel_to_base_frame(
        *pixel, obs.depth, obs.intrinsics, obs.T_base_cam, window=cfg.depth_window
    )
    return target_base, transform_point(obs.T_world_base, target_base)


def _base_pose_for(rendered, robot, obs, pixel, target, rng, cfg: LabelConfig, from_view: np.ndarray, checks):
    """Lift ``pixel`` as the pipeline does and label the base pose for it: ``(target_base,
    target_world, BasePoseLabel)``; ``from_view`` is the path-length field from the view's pose;
    ``checks`` the leg's ``LegChecks`` (None: unchecked). Raises ``LabelError`` when no feasible
    pose is reachable and passes the checks."""
    target_base, target_world = _lift(obs, pixel, cfg)
    ring_clear, accept = None, None
    if checks is not None:
        ring_clear = checks.final_pose_clear
        start, room = rendered.approach.view_poses[-1], rendered.info.room

        def accept(pose):
            return checks.refusal(rendered.grid, start, tuple(pose), target_world, room)

    feasible = feasible_base_poses(
        robot, rendered.grid, rendered.clearance, target_world, rng, cfg.base_pose, arm_clear=ring_clear
    )
    pose = choose_base_pose(
        robot,
        feasible,
        rendered.grid,
        from_view,
        obs.T_world_base,
        target.object_half_height,
        cfg.base_pose,
        accept=accept,
    )
    return target_base, target_world, pose


def _label_pick(
    rendered,
    robot,
    best,
    fmt,
    geometry,
    rng,
    cfg: LabelConfig,
    from_view: np.ndarray,
    checks,
    on_object=None,
):
    """A pick label: a pixel on the target whose lifted point a snap grasp holds (``on_object``, the
    scorer's rule, ``grasp_surface.grasp_on_object``; None skips it) and a base pose for it."""
    info, target, obs = rendered.info, rendered.approach.target, best.observation
    index = info.entity_index(target.entity)
    failure = LabelError("no_affordance", "no pick pixel survives quantisation")
    for _ in range(cfg.draws):
        affordance = pick_affordance(best.entity_image == index, rng, cfg.affordance)
        text, pixel = _quantise(fmt, geometry, affordance.u, affordance.v, target.object_words)
        row, col = min(int(pixel[1]), obs.intrinsics.height - 1), min(int(pixel[0]), obs.intrinsics.width - 1)
        if best.entity_image[row, col] != index:
            continue
        if on_object is not None and not on_object(_lift(obs, pixel, cfg)[1]):
            failure = LabelError("grasp_off_object", "the lifted pick point lies outside the target")
            continue
        try:
            lifted = _base_pose_for(rendered, robot, obs, pixel, target, rng, cfg, from_view, checks)
        except LabelError as error:
            failure = error
            continue
        return None, affordance, text, pixel, lifted
    raise failure


def _label_place(rendered, robot, best, fmt, geometry, rng, cfg: LabelConfig, from_view: np.ndarray, checks):
    info, target, obs = rendered.info, rendered.approach.target, best.observation
    receptacle = info.entity(target.receptacle)
    margin = max(cfg.affordance.place_margin, target.held_radius + 0.01)
    items = [(e.position[:2], float(np.hypot(*e.half_extents[:2]))) for e in info.on(receptacle.name)]

    def reachable(points: np.ndarray) -> np.ndarray:
        """Quick reachability on points rounded to 2 cm (many pixels share a point)."""
        keys, inverse = np.unique(np.round(points / 0.02), axis=0, return_inverse=True)
        ok, _ = quick_reachable(robot, rendered.grid, rendered.clearance, keys * 0.02, rng, cfg.base_pose)
        return ok[inverse.reshape(-1)]

    failure = LabelError("no_affordance", "no place pixel survives quantisation and lifting")
    for relation in relation_order(
        info, receptacle, obs.T_world_cam[:2, 3], margin, rng, cfg.relation_weights, cfg.max_relations
    ):
        for _ in range(cfg.draws):
            try:
                affordance = place_affordance(
                    best.entity_image,
                    obs.depth,
                    obs.intrinsics,
                    obs.T_world_cam,
                    info.entity_index(receptacle.name),
                    receptacle.surface,
                    items,
                    target.held_radius,
                    relation,
                    rng,
                    cfg.affordance,
                    reachable=reachable,
                )
            except LabelError as error:
                failure = error
                break
            text, pixel = _quantise(fmt, geometry, affordance.u, affordance.v, target.receptacle_words)
            try:
                lifted = _base_pose_for(rendered, robot, obs, pixel, target, rng, cfg, from_view, checks)
            except LabelError as error:
                failure = error
                continue
            if _place_point_ok(rendered, relation, target, lifted[1], margin, cfg):
                return relation, affordance, text, pixel, lifted
    raise failure


def label_episode(
    rendered: RenderedEpisode,
    robot,
    point_format: str,
    rng: np.random.Generator,
    cfg: LabelConfig = LabelConfig(),
    scene=None,
) -> LabelledEpisode:
    """All labels of ``rendered`` (module docstring); raises ``LabelError`` when one cannot be met.

    The robot–scene checks need the ``scene`` that was rendered; ``cfg.arm_clearance=None`` skips them."""
    info, target = rendered.info, rendered.approach.target
    checks = None
    if cfg.arm_clearance is not None:
        if scene is None:
            raise ValueError(
                "label_episode: the robot-scene checks need scene=; "
                "set LabelConfig.arm_clearance=None to label without them"
            )
        checks = LegChecks.of_target(scene, robot, target)
    standing = standing_poses(robot, rendered.grid, rendered.clearance, target, rng, cfg.base_pose)
    if len(standing) == 0:
        raise LabelError("no_standing_pose", f"reference points of {target.entity}")
    view = view_label(view_evidence(rendered, robot, standing, cfg.affordance.surface_z_tolerance), cfg.view)
    best = rendered.views[view.best_view]
    fmt = get_format(point_format)
    geometry = image_geometry(
        point_format, best.observation.intrinsics.width, best.observation.intrinsics.height
    )
    from_view = navigation.path_length_field(
        rendered.grid, np.asarray(best.observation.base_pose[:2])[None], robot.agent_radius
    )
    if target.kind == "pick":
        on_object = None if scene is None else (lambda p: grasp_on_object(scene, target.entity, p)[0])
        labelled = _label_pick(rendered, robot, best, fmt, geometry, rng, cfg, from_view, checks, on_object)
    else:
        labelled = _label_place(rendered, robot, best, fmt, geometry, rng, cfg, from_view, checks)
    relation, affordance, text, pixel, (target_base, target_world, pose) = labelled
    instruction = (
        "" if relation is None else relation.instruction(target.object_words, target.receptacle_words)
    )
    task = Task(target.kind, target.object_words, target.receptacle_words, instruction)
    labels = EpisodeLabels(
        task,
        view,
        affordance,
        relation,
        point_format,
        geometry,
        pixel,
        text,
        tuple(float(v) for v in target_base),
        tuple(float(v) for v in target_world),
        pose,
    )
    episode_id = f"{info.family}-s{info.base_seed}-i{info.index:06d}-{target.kind}"
    extras = {
        "scene": {
            "family": info.family,
            "base_seed": info.base_seed,
            "index": info.index,
            "generator_version": info.generator_version,
        },
        "target": target.entity,
    }
    episode = Episode(
        task=task,
        robot=rendered.robot,
        observations=rendered.observations,
        episode_id=episode_id,
        extras=extras,
    )
    return LabelledEpisode(episode, labels, rendered)

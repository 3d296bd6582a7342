"""Render an ``Approach`` into the pipeline's input: K observations from the robot's camera, plus what
labelling needs beside them (per-view entity segmentation, the target's unoccluded pixel count).

Cameras: the robot config's navigation camera (``RobotConfig.intrinsics()``, ``T_base_cam()``) at
full resolution (Stretch 480 x 640 portrait, B2+Z1 640 x 480), or scaled by ``image_scale`` for
speed and tests: width and height are rounded, and fx, cx scale by the width ratio and fy, cy by
the height ratio, so every pixel keeps its ray. ``T_world_cam = T_world_base @ T_base_cam``.

Depth is metric z-depth; pixels that hit nothing (MuJoCo's far plane) are 0, i.e. invalid
(``render.SceneRenderer`` does this). Segmentation is mapped from geom ids to entity indices of
``SceneInfo`` (-1 = none).

Unoccluded target pixels (pick): the target's geoms alone (moved to a spare geom group for one
render) through a camera with the same focal length and a frame twice as wide and tall, drawn at
half resolution so it has the same pixel count as the view: pixels x 4 is the target's area with
nothing in front and no image border (see ``labels.view``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from unilm_nav.engine.episode import Observation
from unilm_nav.engine.geometry import base_pose_to_matrix
from unilm_nav.engine.geometry.camera import CameraIntrinsics
from unilm_nav.engine.geometry.occupancy import OccupancyGrid

from .approach import Approach

ISOLATION_GROUP = 5  # MuJoCo's last geom group; scenes use 0-3
ROBOT_VIEW_GROUPS = (0, 1, 2, 3)


def camera_intrinsics(robot, image_scale: float = 1.0) -> CameraIntrinsics:
    """The robot's camera intrinsics for images scaled by ``image_scale`` (see the module docstring)."""
    if not 0 < image_scale <= 1.0:
        raise ValueError(f"image_scale must be in (0, 1], got {image_scale}")
    full = robot.intrinsics()
    width, height = max(8, round(full.width * image_scale)), max(8, round(full.height * image_scale))
    sx, sy = width / full.width, height / full.height
    return CameraIntrinsics(full.fx * sx, full.fy * sy, full.cx * sx, full.cy * sy, width, height)


def isolation_intrinsics(intrinsics: CameraIntrinsics) -> CameraIntrinsics:
    """Same focal length, frame twice as wide and tall, half resolution: the same W x H pixels."""
    K = intrinsics
    return CameraIntrinsics(
        K.fx / 2, K.fy / 2, (K.cx + K.width / 2) / 2, (K.cy + K.height / 2) / 2, K.width, K.height
    )


@dataclass(frozen=True)
class EpisodeView:
    """One view: the ``Observation`` the pipeline gets, the entity-index image (H x W int32, -1 none)
    and, for a pick target, its unoccluded pixel count (None for place)."""

    observation: Observation
    entity_image: np.ndarray
    unoccluded_pixels: float | None


@dataclass(frozen=True)
class RenderedEpisode:
    """An approach rendered: scene metadata, the robot (a registered name or a robot file's path, what
    the episode's ``Episode.robot`` says), approach, occupancy grid (and its clearance map, m), the K
    views, and seconds spent rendering."""

    info: object
    robot: str
    approach: Approach
    grid: OccupancyGrid
    clearance: np.ndarray
    views: tuple[EpisodeView, ...]
    render_seconds: float

    @property
    def observations(self) -> tuple[Observation, ...]:
        return tuple(v.observation for v in self.views)


@dataclass(frozen=True)
class RenderConfig:
    """Renderer quality. ``shadow_size`` is the shadow map's side (px; MuJoCo's default 4096 makes
    every RGB image slower on a CPU renderer and looks the same at these image sizes as 1024);
    ``msaa_samples`` the multisampling of the offscreen buffer (MuJoCo's ``offsamples``)."""

    image_scale: float = 1.0
    shadow_size: int = 1024
    msaa_samples: int = 4


def make_renderer(model, intrinsics: CameraIntrinsics, cfg: RenderConfig = RenderConfig()):
    """A ``SceneRenderer`` for ``model`` at the intrinsics' size, with ``cfg``'s quality.

    The offscreen framebuffer is set to exactly that size first: the scene specs ask for 1280 x 1280,
    and allocating that buffer is most of what a renderer costs to make.
    """
    from .render import SceneRenderer

    model.vis.global_.offwidth = intrinsics.width
    model.vis.global_.offheight = intrinsics.height
    model.vis.quality.shadowsize = cfg.shadow_size
    model.vis.quality.offsamples = cfg.msaa_samples
    return SceneRenderer(model, intrinsics.width, intrinsics.height)


def _unoccluded_pixels(renderer, scene, geom_ids, T_world_cam, intrinsics) -> float:
    model = scene.model
    saved = model.geom_group[list(geom_ids)].copy()
    model.geom_group[list(geom_ids)] = ISOLATION_GROUP
    try:
        view = renderer.render(
            scene.data,
            T_world_cam,
            isolation_intrinsics(intrinsics),
            rgb=False,
            depth=False,
            geom_groups=(ISOLATION_GROUP,),
        )
    finally:
        model.geom_group[list(geom_ids)] = saved
    return 4.0 * float(np.isin(view.segmentation, geom_ids).sum())


def render_episode(
    scene, robot, approach: Approach, grid, clearance, renderer, intrinsics, robot_ref: str | None = None
) -> RenderedEpisode:
    """Render the K views of ``approach`` in ``scene`` with ``renderer`` (see the module docstring).

    ``robot_ref`` is how the episode names ``robot``: the registered name or robot file path it was
    loaded from (default ``robot.name``, right for a registered robot only)."""
    info = scene.info
    T_base_cam = robot.T_base_cam()
    target = info.entity(approach.target.entity)
    start = time.perf_counter()
    views = []
    for pose in approach.view_poses:
        T_world_cam = base_pose_to_matrix(*pose) @ T_base_cam
        view = renderer.render(scene.data, T_world_cam, intrinsics, geom_groups=ROBOT_VIEW_GROUPS)
        unoccluded = None
        if approach.target.kind == "pick":
            unoccluded = _unoccluded_pixels(renderer, scene, target.geom_ids, T_world_cam, intrinsics)
        observation = Observation(view.rgb, view.depth, intrinsics, T_world_cam, pose)
        views.append(EpisodeView(observation, info.entity_index_image(view.segmentation), unoccluded))
    seconds = time.perf_counter() - start
    ref = robot.name if robot_ref is None else str(robot_ref)
    return RenderedEpisode(info, ref, approach, grid, clearance, tuple(views), seconds)

"""Baselines and the upper bound: methods that answer without a model.

- ``oracle``: the labels (best view, label pixel and its lifted point, label base pose and arm
  settings). The benchmark's own sanity check: it must succeed on >= 95 % of episodes.
- ``heuristic`` (HomeRobot OVMM style): perception from the *last* view with its ground-truth
  segmentation as the perception oracle; pick: the target-mask pixel deepest inside the mask; place:
  the receptacle-top pixel deepest inside the largest flat patch (receptacle pixels at the modal
  height, largest connected component); lift it, then drive straight toward it along the approach
  direction to the standoff at which it sits at 75 % of the arm's reach, face it, extend. No
  collision reasoning: that is what it lacks.
- ``no_last_mile``: oracle view and point, but the base only turns (to face the point) where
  object navigation left it (the last view's pose).
- ``random``: a random view, pixel and pose within 1.5 m, seeded by the leg's id.

Each is a ``Method``: ``goals(legs) -> list[Goal]`` for a batch of ``episodes.Leg``.
"""

from __future__ import annotations

import math
import zlib

import numpy as np

from unilm_nav.registry import lookup

from .goal import Goal

RANDOM_RADIUS = 1.5  # m
STANDOFF_FRACTION = 0.75
DEPTH_WINDOW = 5  # the pipeline's PipelineConfig.depth_window


class Method:
    """A benchmark method: one ``Goal`` per leg, in order."""

    name = "method"

    def goals(self, legs) -> list[Goal]:
        raise NotImplementedError

    def close(self) -> None:
        """Release what the method holds (a model); the default holds nothing."""


def lift(leg, view: int, pixel) -> tuple[float, float, float]:
    """World point (m) at ``pixel`` of ``view``, lifted as the pipeline lifts (median depth window)."""
    from unilm_nav.engine.geometry import lift_pixel_to_base_frame, transform_point

    obs = leg.episode.observations[view]
    base = lift_pixel_to_base_frame(*pixel, obs.depth, obs.intrinsics, obs.T_base_cam, window=DEPTH_WINDOW)
    return tuple(float(v) for v in transform_point(obs.T_world_base, base))


def facing_pose(robot, xy, target_world) -> tuple[float, float, float]:
    from unilm_nav.engine.geometry import heading_to_face

    return (float(xy[0]), float(xy[1]), heading_to_face(xy, target_world[:2], robot.arm.mount_angle))


class Oracle(Method):
    name = "oracle"

    def goals(self, legs) -> list[Goal]:
        out = []
        for leg in legs:
            labels = leg.labels
            pose = labels.base_pose
            out.append(
                Goal(
                    view=labels.view.best_view,
                    pixel=tuple(labels.pixel),
                    target_world=tuple(labels.target_world),
                    pose_world=tuple(pose.pose_world),
                    arm_reach=pose.arm_reach,
                    arm_lift=pose.arm_lift,
                )
            )
        return out


class NoLastMile(Method):
    name = "no_last_mile"

    def goals(self, legs) -> list[Goal]:
        out = []
        for leg in legs:
            labels, robot = leg.labels, leg.episode.robot_config
            target = tuple(labels.target_world)
            pose = facing_pose(robot, leg.start_pose[:2], target)
            out.append(
                Goal(
                    view=labels.view.best_view,
                    pixel=tuple(labels.pixel),
                    target_world=target,
                    pose_world=pose,
                )
            )
        return out


class RandomMethod(Method):
    name = "random"

    def goals(self, legs) -> list[Goal]:
        from unilm_nav.engine.geometry import DepthUnavailableError

        out = []
        for leg in legs:
            rng = np.random.default_rng(zlib.crc32(leg.leg_id.encode()))
            view = int(rng.integers(leg.episode.num_views))
            K = leg.episode.observations[view].intrinsics
            pixel = (float(rng.uniform(0, K.width)), float(rng.uniform(0, K.height)))
            r, a = RANDOM_RADIUS * math.sqrt(float(rng.random())), float(rng.uniform(-math.pi, math.pi))
            x, y, _ = leg.start_pose
            pose = (x + r * math.cos(a), y + r * math.sin(a), float(rng.uniform(-math.pi, math.pi)))
            try:
                target = lift(leg, view, pixel)
            except (DepthUnavailableError, ValueError) as error:
                out.append(Goal(view=view, pixel=pixel, failed_stage="lifting", failure=str(error)))
                continue
            out.append(Goal(view=view, pixel=pixel, target_world=target, pose_world=pose))
        return out


def deepest_pixel(mask: np.ndarray) -> tuple[float, float] | None:
    """Centre ``(u, v)`` of the mask pixel farthest from the mask's edge (image border = edge)."""
    from unilm_nav.data_gen.labels.affordance import distance_inside

    if not mask.any():
        return None
    depth = distance_inside(mask)
    row, col = np.unravel_index(int(np.argmax(depth)), depth.shape)
    return float(col) + 0.5, float(row) + 0.5


def largest_flat_patch(leg, view: int, entity_index: int, bin_m: float = 0.01) -> np.ndarray:
    """Mask of the receptacle's largest flat, horizontal patch in ``view``: its pixels whose lifted
    height is within one ``bin_m`` of the modal height (its top, since legs and sides spread over many
    heights), largest 8-connected component."""
    import cv2
    from unilm_nav.data_gen.labels.affordance import lift_pixels_to_world

    obs, image = leg.episode.observations[view], leg.rendered.views[view].entity_image
    rows, cols, points = lift_pixels_to_world(
        image == entity_index, obs.depth, obs.intrinsics, obs.T_world_cam
    )
    patch = np.zeros(image.shape, dtype=np.uint8)
    if len(rows) == 0:
        return patch.astype(bool)
    bins = np.round(points[:, 2] / bin_m).astype(int)
    values, counts = np.unique(bins, return_counts=True)
    mode = values[int(np.argmax(counts))]
    keep = np.abs(bins - mode) <= 1
    patch[rows[keep], cols[keep]] = 1
    count, labels, stats, _ = cv2.connectedComponentsWithStats(patch, connectivity=8)
    if count <= 1:
        return patch.astype(bool)
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return labels == largest


class Heuristic(Method):
    name = "heuristic"

    def goals(self, legs) -> list[Goal]:
        from unilm_nav.data_gen.labels.base_pose import standing_distance
        from unilm_nav.engine.geometry import DepthUnavailableError

        out = []
        for leg in legs:
            robot, info = leg.episode.robot_config, leg.rendered.info
            view = leg.episode.num_views - 1
            if leg.kind == "pick":
                mask = leg.rendered.views[view].entity_image == info.entity_index(leg.object_name)
            else:
                mask = largest_flat_patch(leg, view, info.entity_index(leg.receptacle_name))
            pixel = deepest_pixel(mask)
            if pixel is None:
                out.append(
                    Goal(view=view, failed_stage="affordance", failure="the target is not in the last view")
                )
                continue
            try:
                target = lift(leg, view, pixel)
            except (DepthUnavailableError, ValueError) as error:
                out.append(Goal(view=view, pixel=pixel, failed_stage="lifting", failure=str(error)))
                continue
            d = standing_distance(robot, STANDOFF_FRACTION, round(target[2], 4))
            d = STANDOFF_FRACTION * robot.arm.max_reach if d is None else d
            here = np.asarray(leg.start_pose[:2])
            towards = np.asarray(target[:2]) - here
            towards /= max(float(np.linalg.norm(towards)), 1e-9)
            pose = facing_pose(robot, np.asarray(target[:2]) - d * towards, target)
            out.append(Goal(view=view, pixel=pixel, target_world=target, pose_world=pose))
        return out


BASELINES = {"oracle": Oracle, "heuristic": Heuristic, "no_last_mile": NoLastMile, "random": RandomMethod}


def get_baseline(name: str) -> Method:
    """A new instance of the baseline registered as ``name``; a typo raises ``UnknownNameError`` (a
    ``KeyError``) listing the valid names and the nearest."""
    return lookup(name, BASELINES, "baseline")()

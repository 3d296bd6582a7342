"""What the labellers read from a rendered episode: per-view evidence for view selection, and the
candidate relations of a place instruction in a seeded order. Pure functions of the episode's arrays
and scene metadata."""

from __future__ import annotations

import numpy as np

from . import navigation
from .episodes import RenderedEpisode
from .labels.affordance import surface_pixels
from .labels.relations import CORNERS, PlacementRelation, relation_for
from .labels.view import ViewEvidence, projected_area

_DIRECTIONS = ("in_front_of", "behind", "left_of", "right_of")


def _surface_corners(surface) -> np.ndarray:
    corners = surface.rect.corners()
    return np.column_stack([corners, np.full(4, surface.height)])


def view_evidence(
    rendered: RenderedEpisode, robot, standing: np.ndarray, z_tolerance: float
) -> list[ViewEvidence]:
    """Per-view evidence (``labels.view``); ``standing`` are the base poses (N x 3) the robot can drive
    to and manipulate from (``approach.standing_poses``); ``z_tolerance`` (m) decides which receptacle
    pixels are on its top surface."""
    info, target = rendered.info, rendered.approach.target
    field_m = navigation.path_length_field(rendered.grid, standing[:, :2], robot.agent_radius)
    evidence = []
    for view in rendered.views:
        obs = view.observation
        if target.kind == "pick":
            visible = int((view.entity_image == info.entity_index(target.entity)).sum())
            unoccluded = float(view.unoccluded_pixels)
        else:
            receptacle = info.entity(target.receptacle)
            rows, _, _ = surface_pixels(
                view.entity_image,
                obs.depth,
                obs.intrinsics,
                obs.T_world_cam,
                info.entity_index(receptacle.name),
                receptacle.surface,
                z_tolerance,
            )
            visible = len(rows)
            unoccluded = projected_area(_surface_corners(receptacle.surface), obs.T_world_cam, obs.intrinsics)
        r, c = rendered.grid.cell_of(*obs.base_pose[:2])
        path = float(field_m[r, c])
        straight = float(np.hypot(*(standing[:, :2] - np.asarray(obs.base_pose[:2])).T).min())
        evidence.append(
            ViewEvidence(visible, unoccluded, obs.rgb.shape[0] * obs.rgb.shape[1], path, straight)
        )
    return evidence


def relation_order(
    info, receptacle, camera_xy, margin: float, rng, weights: tuple[tuple[str, float], ...], limit: int
) -> list[PlacementRelation]:
    """Relations to try, seeded: groups (``on``, ``anchor``, ``corner``) drawn by ``weights`` without
    replacement, each group's relations shuffled, the first ``limit`` kept, then plain ``on`` last as
    the fallback."""
    surface = receptacle.surface
    anchors = list(info.with_role("anchor"))
    anchors = [a for a in anchors if a.support == receptacle.name]
    groups = {
        "on": [relation_for("on", surface, margin, camera_xy)],
        "anchor": [
            relation_for(k, surface, margin, camera_xy, anchor=a) for a in anchors for k in _DIRECTIONS
        ],
        "corner": [relation_for("corner", surface, margin, camera_xy, corner=c) for c in CORNERS]
        + [
            relation_for("corner", surface, margin, camera_xy, anchor=a, corner=c)
            for a in anchors
            for c in CORNERS
        ],
    }
    names = [n for n, _ in weights if groups.get(n)]
    weights = np.array([w for n, w in weights if groups.get(n)], dtype=float)
    order: list[PlacementRelation] = []
    while names:
        i = int(rng.choice(len(names), p=weights / weights.sum()))
        group = groups[names.pop(i)]
        weights = np.delete(weights, i)
        order += [group[int(j)] for j in rng.permutation(len(group))]
    return order[:limit] + groups["on"]

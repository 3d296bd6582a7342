"""The affordance label: one pixel of the selected view (continuous pixels, centre of a pixel).

Pick: a pixel of the target object's silhouette as the segmentation shows it (so visible), as far
as possible from the silhouette's edge: the Euclidean distance transform of the mask (image border
counting as edge, since the object may continue beyond it); the label is a seeded draw among the
pixels within ``top_fraction`` of the deepest one, so it is not always the same centroid-like spot.

Place: a pixel of the receptacle's top surface, found by lifting the receptacle's pixels with the
rendered depth: world height within ``surface_z_tolerance`` of the surface and inside its
rectangle. Of those, valid pixels are at least ``margin`` from the surface edges (``margin`` is the
larger of ``place_margin`` and the held object's radius plus 1 cm, so the object fits), at least the
held object's radius plus ``object_gap`` from every thing standing on the surface (their bounding
circles), inside the instruction's relation (``relations``) and, as the prompt asks ("reachable by
the robot"), reachable from some collision-free base pose (a caller-given predicate). A valid pixel must also be
``min_clearance_px`` deep inside the valid region in the image, so the pipeline's depth window
around it stays on the surface. The label is a seeded draw among valid pixels whose metric
clearance is within ``top_fraction`` of the best.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from unilm_nav.engine.geometry.camera import CameraIntrinsics
from unilm_nav.engine.geometry.point_snap import distance_inside  # noqa: F401  (re-exported: labels, baselines)

from .errors import LabelError


@dataclass(frozen=True)
class AffordanceConfig:
    pick_min_clearance_px: float = 2.0
    top_fraction: float = 0.8
    place_margin: float = 0.05  # m from the surface's edges
    object_gap: float = 0.02  # m between the held object and anything on the surface
    surface_z_tolerance: float = 0.015  # m
    place_min_clearance_px: float = 2.0  # px: most of the pipeline's 5 x 5 depth window stays on the region
    min_region_pixels: int = 12


@dataclass(frozen=True)
class AffordanceLabel:
    """``(u, v)`` continuous pixel; ``region_pixels`` the valid region it was drawn from (and its
    bounding box ``u0, v0, u1, v1``), ``candidates`` the top pixels sampled among; ``clearance_px``
    its depth inside the region (pixels); place also has ``margin`` (m, from the edges) and
    ``clearance_m``: how much further (m) the point is from the nearest edge-margin or object limit."""

    kind: str
    u: float
    v: float
    region_pixels: int
    region_bbox: tuple[int, int, int, int]
    candidates: int
    clearance_px: float
    clearance_m: float | None = None
    margin: float | None = None

    def to_dict(self) -> dict:
        import dataclasses

        return dataclasses.asdict(self)


def _bbox(mask: np.ndarray) -> tuple[int, int, int, int]:
    rows, cols = np.nonzero(mask)
    return int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1


def _draw(rng: np.random.Generator, rows: np.ndarray, cols: np.ndarray) -> tuple[float, float]:
    i = int(rng.integers(len(rows)))
    return float(cols[i]) + 0.5, float(rows[i]) + 0.5


def pick_affordance(
    target_mask: np.ndarray, rng: np.random.Generator, cfg: AffordanceConfig = AffordanceConfig()
) -> AffordanceLabel:
    """The pick pixel of a target's visible silhouette ``target_mask`` (H x W bool)."""
    mask = np.asarray(target_mask, dtype=bool)
    if mask.sum() < cfg.min_region_pixels:
        raise LabelError("pick_target_too_small", f"{int(mask.sum())} visible pixels")
    depth = distance_inside(mask)
    best = float(depth.max())
    if best < cfg.pick_min_clearance_px:
        raise LabelError("pick_target_too_thin", f"deepest pixel is {best:.1f} px from the edge")
    rows, cols = np.nonzero(depth >= max(cfg.pick_min_clearance_px, cfg.top_fraction * best))
    u, v = _draw(rng, rows, cols)
    return AffordanceLabel(
        "pick", u, v, int(mask.sum()), _bbox(mask), len(rows), float(depth[int(v), int(u)])
    )


def lift_pixels_to_world(
    mask: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics, T_world_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Rows/cols of the ``mask`` pixels with valid depth, and their world points (N x 3, m), lifted
    through the pixel centres with the pinhole model (``engine.geometry.camera``'s convention)."""
    rows, cols = np.nonzero(mask & np.isfinite(depth) & (depth > 0))
    z = depth[rows, cols].astype(np.float64)
    cam = np.stack(
        [
            (cols + 0.5 - intrinsics.cx) / intrinsics.fx * z,
            (rows + 0.5 - intrinsics.cy) / intrinsics.fy * z,
            z,
        ],
        axis=1,
    )
    T = np.asarray(T_world_cam, dtype=np.float64)
    return rows, cols, cam @ T[:3, :3].T + T[:3, 3]


def surface_pixels(
    entity_image: np.ndarray,
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    T_world_cam: np.ndarray,
    receptacle_index: int,
    surface,
    z_tolerance: float = 0.015,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels showing the top surface of a receptacle: ``(rows, cols, world points)`` of the pixels whose
    entity is ``receptacle_index`` and whose lifted point lies on ``surface`` (a ``scenes.Surface``:
    within ``z_tolerance`` m of its height, inside its rectangle)."""
    rows, cols, points = lift_pixels_to_world(
        entity_image == receptacle_index, depth, intrinsics, T_world_cam
    )
    on = (np.abs(points[:, 2] - surface.height) <= z_tolerance) & surface.rect.contains(points[:, :2])
    return rows[on], cols[on], points[on]


def place_affordance(
    entity_image: np.ndarray,
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    T_world_cam: np.ndarray,
    receptacle_index: int,
    surface,
    items: Sequence[tuple[tuple[float, float], float]],
    held_radius: float,
    relation,
    rng: np.random.Generator,
    cfg: AffordanceConfig = AffordanceConfig(),
    reachable=None,
) -> AffordanceLabel:
    """The place pixel (module docstring). ``items`` are ``(centre xy, radius)`` bounding circles (m)
    of the things on the surface; ``relation`` a ``relations.PlacementRelation``; ``reachable``,
    when given, maps N x 3 world points to a bool per point: whether the robot can reach it (e.g.
    ``reachability.quick_reachable``)."""
    rows, cols, points = surface_pixels(
        entity_image, depth, intrinsics, T_world_cam, receptacle_index, surface, cfg.surface_z_tolerance
    )
    if len(rows) < cfg.min_region_pixels:
        raise LabelError("surface_not_visible", f"{len(rows)} surface pixels in the selected view")
    margin = max(cfg.place_margin, held_radius + 0.01)
    local = np.abs(surface.rect.to_local(points[:, :2]))
    clearance = np.minimum(surface.half_size[0] - local[:, 0], surface.half_size[1] - local[:, 1]) - margin
    for centre, radius in items:
        away = np.hypot(*(points[:, :2] - np.asarray(centre)).T) - radius - held_radius - cfg.object_gap
        clearance = np.minimum(clearance, away)
    valid = (clearance >= 0.0) & relation.holds(points[:, :2])
    if reachable is not None and valid.any():
        valid[valid] = reachable(points[valid])
    region = np.zeros(entity_image.shape, dtype=bool)
    region[rows[valid], cols[valid]] = True
    if region.sum() < cfg.min_region_pixels:
        raise LabelError("no_free_place", f"{int(region.sum())} valid pixels for relation {relation.kind}")
    depth_px = distance_inside(region)
    deep = depth_px[rows, cols] >= cfg.place_min_clearance_px
    keep = valid & deep
    if not keep.any():
        raise LabelError("no_free_place", "the valid region is too thin in the image")
    best = float(clearance[keep].max())
    chosen = keep & (clearance >= cfg.top_fraction * best)
    u, v = _draw(rng, rows[chosen], cols[chosen])
    at = (rows == int(v)) & (cols == int(u))
    return AffordanceLabel(
        "place",
        u,
        v,
        int(region.sum()),
        _bbox(region),
        int(chosen.sum()),
        float(depth_px[int(v), int(u)]),
        clearance_m=float(clearance[at][0]),
        margin=float(margin),
    )

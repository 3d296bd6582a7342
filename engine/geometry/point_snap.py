"""Snap a grounded point onto what the depth view says is there: an object (pick) or free surface (place).

Why: a small model's point often lands on the right spot of the scene but a few pixels off a small
object (on the table beside it), and a place point near a receptacle's edge or on an item standing
on it. The depth view holds the geometry to correct both without any labels: lift every pixel to
the world (z up, floor at 0), find the horizontal support surface under the point (the modal
height of the horizontal pixels around it), then

- **pick**: the things standing on that surface are the pixels above it, cut apart where depth
  jumps; the small one nearest the point wins and the point moves to its most interior pixel (the
  farthest from its silhouette's edge, as a grasp point should be);
- **place**: the free surface is the support's horizontal pixels at its height, connected to the
  point; the point moves to the nearest such pixel whose clearance (its distance to the free
  region's edge: the surface's rim, an item on it, or what hides it) is at least ``place_margin_m``,
  so the model's choice of where (left of, behind, ...) is kept as far as the geometry allows.

If nothing fits within ``radius_fraction`` of the image width, the point is kept: the snap never
moves a point to something the model did not point near. Every function is pure numpy/OpenCV on
one view; ``snap_point`` returns the new pixel and why (``SnapResult``), for the pipeline's record.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from unilm_nav.errors import UserError

from .camera import CameraIntrinsics
from .depth import valid_depth_mask


class SnapConfigError(UserError, ValueError):
    """A ``SnapConfig`` field out of range; the message names the field and the value."""


@dataclass(frozen=True)
class SnapConfig:
    """Tolerances of the snap (metres unless the name says otherwise).

    ``radius_fraction``: how far (fraction of the image width) from the point an object or free
    spot may be; ``horizontal_cos``: a pixel is horizontal if its normal's z is above this;
    ``height_bin``: the support height's histogram bin; ``above_surface``: how far above the
    support a pixel must be to belong to a thing on it; ``max_object_size``: the largest extent
    a pickable thing may have (larger: furniture, a wall); ``depth_jump``: relative depth change
    between neighbours that separates two things; ``min_object_pixels``: the fewest pixels a
    thing may show; ``place_margin_m``: the clearance a place point needs.
    """

    radius_fraction: float = 0.25
    horizontal_cos: float = 0.9
    height_bin: float = 0.01
    min_support_height: float = 0.1
    above_surface: float = 0.012
    max_object_size: float = 0.35
    depth_jump: float = 0.04
    min_object_pixels: int = 4
    place_margin_m: float = 0.12

    def __post_init__(self) -> None:
        for name in (
            "radius_fraction",
            "horizontal_cos",
            "height_bin",
            "above_surface",
            "max_object_size",
            "depth_jump",
            "place_margin_m",
        ):
            value = getattr(self, name)
            if not (_is_number(value) and np.isfinite(value) and value > 0):
                raise SnapConfigError(f"SnapConfig.{name} must be a positive finite number, got {value!r}")
        if self.horizontal_cos > 1.0:
            raise SnapConfigError(
                f"SnapConfig.horizontal_cos is a cosine: at most 1, got {self.horizontal_cos!r}"
            )
        if not (
            _is_number(self.min_support_height)
            and np.isfinite(self.min_support_height)
            and self.min_support_height >= 0
        ):
            raise SnapConfigError(
                f"SnapConfig.min_support_height must be a finite height >= 0 (m), got "
                f"{self.min_support_height!r}"
            )
        if not (
            isinstance(self.min_object_pixels, int)
            and not isinstance(self.min_object_pixels, bool)
            and self.min_object_pixels >= 1
        ):
            raise SnapConfigError(
                f"SnapConfig.min_object_pixels must be an integer >= 1, got {self.min_object_pixels!r}"
            )


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


@dataclass(frozen=True)
class SnapResult:
    """``pixel``: the point to use (the input when ``moved`` is False); ``reason``: what was found."""

    pixel: tuple[float, float]
    moved: bool
    reason: str
    support_height: float | None = None

    def __post_init__(self) -> None:  # plain Python numbers, so the stage record is JSON
        object.__setattr__(self, "pixel", (float(self.pixel[0]), float(self.pixel[1])))
        object.__setattr__(self, "moved", bool(self.moved))
        if self.support_height is not None:
            object.__setattr__(self, "support_height", float(self.support_height))

    def to_dict(self) -> dict:
        return {
            "pixel": list(self.pixel),
            "moved": self.moved,
            "reason": self.reason,
            "support_height": self.support_height,
        }


def lift_image(depth: np.ndarray, intrinsics: CameraIntrinsics, T_world_cam: np.ndarray) -> np.ndarray:
    """``H x W x 3`` world points (m) of every pixel centre; NaN where depth is invalid."""
    d = np.asarray(depth, dtype=np.float64)
    height, width = d.shape
    cols, rows = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    z = np.where(valid_depth_mask(d), d, np.nan)
    cam = np.stack(
        [(cols - intrinsics.cx) / intrinsics.fx * z, (rows - intrinsics.cy) / intrinsics.fy * z, z], axis=-1
    )
    T = np.asarray(T_world_cam, dtype=np.float64)
    return cam @ T[:3, :3].T + T[:3, 3]


def horizontal_mask(points: np.ndarray, cos_min: float) -> np.ndarray:
    """Pixels whose surface normal (from the neighbours' 3D differences) points up or down."""
    du = np.full_like(points, np.nan)
    dv = np.full_like(points, np.nan)
    du[:, 1:-1] = points[:, 2:] - points[:, :-2]
    dv[1:-1] = points[2:] - points[:-2]
    normal = np.cross(du, dv)
    norm = np.linalg.norm(normal, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        nz = np.abs(normal[..., 2]) / norm
    return np.nan_to_num(nz, nan=0.0) > cos_min


def depth_edges(depth: np.ndarray, jump: float) -> np.ndarray:
    """Pixels where depth changes by more than ``jump`` (relative) to a 4-neighbour, or is invalid."""
    d = np.where(valid_depth_mask(depth), np.asarray(depth, dtype=np.float64), np.nan)
    edge = ~np.isfinite(d)
    with np.errstate(invalid="ignore"):
        for axis in (0, 1):
            diff = np.abs(np.diff(d, axis=axis)) / np.fmin(
                np.delete(d, -1, axis=axis), np.delete(d, 0, axis=axis)
            )
            big = np.nan_to_num(diff, nan=1.0) > jump
            if axis == 0:
                edge[:-1] |= big
                edge[1:] |= big
            else:
                edge[:, :-1] |= big
                edge[:, 1:] |= big
    return edge


def _disk(shape: tuple[int, int], u: float, v: float, radius: float) -> np.ndarray:
    rows, cols = np.ogrid[: shape[0], : shape[1]]
    return (cols + 0.5 - u) ** 2 + (rows + 0.5 - v) ** 2 <= radius**2


def support_height(
    heights: np.ndarray, horizontal: np.ndarray, near: np.ndarray, cfg: SnapConfig
) -> float | None:
    """Modal height (m) of the horizontal pixels in ``near`` above ``min_support_height`` (not the
    floor): the surface the target stands on, or the receptacle's top."""
    pick = near & horizontal & np.isfinite(heights) & (heights > cfg.min_support_height)
    if pick.sum() < cfg.min_object_pixels:
        return None
    bins = np.round(heights[pick] / cfg.height_bin).astype(int)
    values, counts = np.unique(bins, return_counts=True)
    return float(values[int(np.argmax(counts))] * cfg.height_bin)


def distance_inside(mask: np.ndarray) -> np.ndarray:
    """Per pixel of a bool mask: Euclidean distance (pixels) to the nearest pixel outside it, with
    everything beyond the image border counting as outside; 0 outside the mask. (The labels'
    grasp and place pixels use it too: ``data_gen.labels.affordance``.)"""
    import cv2

    padded = np.zeros((mask.shape[0] + 2, mask.shape[1] + 2), dtype=np.uint8)
    padded[1:-1, 1:-1] = mask
    return cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]


def _distance_to(mask: np.ndarray, u: float, v: float) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    return np.hypot(cols + 0.5 - u, rows + 0.5 - v)


def snap_pick(points: np.ndarray, depth: np.ndarray, u: float, v: float, cfg: SnapConfig) -> SnapResult:
    """The most interior pixel of the small thing standing on the support nearest ``(u, v)``."""
    import cv2

    heights = points[..., 2]
    radius = cfg.radius_fraction * depth.shape[1]
    near = _disk(depth.shape, u, v, radius)
    h = support_height(heights, horizontal_mask(points, cfg.horizontal_cos), near, cfg)
    if h is None:
        return SnapResult((u, v), False, "no horizontal support surface near the point")
    with np.errstate(invalid="ignore"):
        above = (heights > h + cfg.above_surface) & (heights < h + cfg.max_object_size)
    things = (above & ~depth_edges(depth, cfg.depth_jump)).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(things, connectivity=4)
    best, best_distance = 0, np.inf
    for label in range(1, count):
        if stats[label, cv2.CC_STAT_AREA] < cfg.min_object_pixels:
            continue
        mask = labels == label
        if not (mask & near).any():
            continue
        xyz = points[mask]
        low, high = np.nanmin(xyz, axis=0), np.nanmax(xyz, axis=0)
        if (
            max(high[0] - low[0], high[1] - low[1]) > cfg.max_object_size
            or low[2] > h + 3 * cfg.above_surface + 0.02
        ):
            continue  # furniture or a wall; or floating above the support (a shelf above, not a thing on it)
        distance = float(_distance_to(mask, u, v).min())
        if distance < best_distance:
            best, best_distance = label, distance
    if best == 0 or best_distance > radius:
        return SnapResult((u, v), False, "no small thing on the support near the point", h)
    inside = distance_inside(labels == best)
    row, col = np.unravel_index(int(np.argmax(inside)), inside.shape)
    return SnapResult(
        (float(col) + 0.5, float(row) + 0.5),
        True,
        f"moved {best_distance:.1f} px to a thing on the {h:.2f} m surface",
        h,
    )


def snap_place(
    points: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics, u: float, v: float, cfg: SnapConfig
) -> SnapResult:
    """The free support pixel nearest ``(u, v)`` with at least ``place_margin_m`` of clearance."""
    import cv2

    heights = points[..., 2]
    radius = cfg.radius_fraction * depth.shape[1]
    near = _disk(depth.shape, u, v, radius)
    horizontal = horizontal_mask(points, cfg.horizontal_cos)
    h = support_height(heights, horizontal, near, cfg)
    if h is None:
        return SnapResult((u, v), False, "no horizontal support surface near the point")
    with np.errstate(invalid="ignore"):
        free = horizontal & (np.abs(heights - h) <= cfg.height_bin) & ~depth_edges(depth, cfg.depth_jump)
    count, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=4)
    if count <= 1:
        return SnapResult((u, v), False, "no free surface near the point", h)
    reach = free & near
    if not reach.any():
        return SnapResult((u, v), False, "no free surface near the point", h)
    rows, cols = np.nonzero(reach)
    nearest = int(np.argmin(np.hypot(cols + 0.5 - u, rows + 0.5 - v)))
    region = labels == labels[rows[nearest], cols[nearest]]
    # Clearance in metres: pixels to the region's edge times the pixel's footprint (z / f); an
    # oblique view foreshortens the surface, so this underestimates the clearance: conservative.
    metres_per_pixel = np.where(valid_depth_mask(depth), depth, np.inf) / max(intrinsics.fx, intrinsics.fy)
    clearance = distance_inside(region) * metres_per_pixel
    ok = region & (clearance >= cfg.place_margin_m)
    rows, cols = np.nonzero(ok if ok.any() else region & (clearance >= clearance[region].max()))
    distance = np.hypot(cols + 0.5 - u, rows + 0.5 - v)
    i = int(np.argmin(distance))
    if distance[i] > radius:
        return SnapResult((u, v), False, "no free spot with clearance near the point", h)
    moved = distance[i] > 0.71  # another pixel than the one the point is in
    pixel = (float(cols[i]) + 0.5, float(rows[i]) + 0.5) if moved else (u, v)
    reason = (
        (
            f"moved {distance[i]:.1f} px to free surface at {h:.2f} m with "
            f"{min(clearance[rows[i], cols[i]], 9.99):.2f} m clearance"
        )
        if moved
        else "already on free surface"
    )
    return SnapResult(pixel, moved, reason, h)


def snap_point(
    kind: str,
    u: float,
    v: float,
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    T_world_cam: np.ndarray,
    cfg: SnapConfig = SnapConfig(),
) -> SnapResult:
    """Snap ``(u, v)`` of a ``kind`` ("pick" or "place") leg on one view (module docstring)."""
    d = np.asarray(depth)
    if d.ndim != 2 or d.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(
            f"depth is {d.shape} but the intrinsics describe {intrinsics.height}x{intrinsics.width} (H x W)"
        )
    if not (np.isfinite(u) and np.isfinite(v) and 0 <= u < d.shape[1] and 0 <= v < d.shape[0]):
        raise ValueError(f"pixel (u={u}, v={v}) is outside the {d.shape[1]}x{d.shape[0]} view")
    points = lift_image(d, intrinsics, T_world_cam)
    if kind == "pick":
        return snap_pick(points, d, float(u), float(v), cfg)
    if kind == "place":
        return snap_place(points, d, intrinsics, float(u), float(v), cfg)
    raise ValueError(f"snap_point: kind must be 'pick' or 'place', got {kind!r}")

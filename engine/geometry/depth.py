"""Robust depth at a pixel: the median of valid depth around it, and only ever of the pixel's own surface.

A model's affordance pixel often lands on a silhouette edge or a depth hole (a specular patch, a
black screen, the far clip). One pixel's depth is then noise or invalid; the median of a small
window is the value of the surface most of the window sees. Depth is metric z-depth in metres;
0, NaN and inf are invalid (DESIGN conventions).

When the pixel's own depth is invalid, widening the window until something is valid is only right
if what it finds is the same surface. A small hole in one surface is ringed by that surface; an
object that reads no depth at all (glass, matte black) is ringed by whatever is behind it, and
filling it from that ring lifts the target onto the table behind: a miss the size of the
object-to-background distance, with a run that says ``ok``. :mod:`.depth_holes` tells the two
apart (size, and whether the ring is one surface); every refusal is a
:class:`DepthUnavailableError` (subclasses say which cue), the pipeline's typed lifting failure,
and :class:`DepthSample` says how far the window widened, for the stage record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from unilm_nav.errors import UserError

from .depth_holes import MAX_OFF_SURFACE, fill_hole, hole_limit_px, hole_ring, in_invalid_square


class DepthUnavailableError(UserError, ValueError):
    """No valid depth of the pixel's own surface near a pixel; the pipeline's typed lifting failure.

    ``u, v`` is the continuous pixel asked about; ``window`` the side (pixels) of the largest
    square window that was searched (subclasses say what theirs is). This class itself means
    nothing valid was found even in the widest window tried; :class:`InvalidDepthRegionError` and
    :class:`DepthDiscontinuityError` mean something valid was found but is not the pixel's surface.
    """

    reason = "no_valid_depth"

    def __init__(self, u: float, v: float, window: int, shape: tuple[int, ...], message: str = ""):
        self.u, self.v, self.window = u, v, window
        super().__init__(
            message
            or f"no valid depth (finite and > 0 m) at pixel (u={u:.1f}, v={v:.1f}) in any window up to "
            f"{window}x{window} px of the {shape[1]}x{shape[0]} depth image; pick a pixel on a surface "
            f"the depth camera sees, or pass a larger max_window"
        )

    def to_dict(self) -> dict:
        """The failure for a stage record: which cue refused, and the window it concerns (px)."""
        return {"reason": self.reason, "pixel": [self.u, self.v], "depth_window_px": self.window}


class InvalidDepthRegionError(DepthUnavailableError):
    """The pixel lies in an invalid-depth region too large to be a hole: an object that reads no depth.

    ``window`` is the side (px) of the all-invalid square found around the pixel (``max_hole + 1``).
    """

    reason = "invalid_region"

    def __init__(self, u: float, v: float, max_hole: int, shape: tuple[int, ...]):
        side = max_hole + 1
        super().__init__(
            u,
            v,
            side,
            shape,
            f"no depth of the surface at pixel (u={u:.1f}, v={v:.1f}): it lies in a region of invalid "
            f"depth (0, NaN or inf) holding a {side}x{side} px square, wider than the largest hole "
            f"filled ({max_hole}x{max_hole} px of the {shape[1]}x{shape[0]} depth image), as a glass, "
            f"black or out-of-range object reads; the valid depth around it is what lies behind, so it "
            f"is not used. Point at a surface the depth camera sees, or pass a larger max_hole",
        )


class DepthDiscontinuityError(DepthUnavailableError):
    """The pixel's depth is invalid and the ring of valid depth around its hole is not one surface.

    ``window`` is the side (px) of the window in which the nearest valid depth was found;
    ``off_surface`` the share of the ring off the plane that fits the rest by more than
    ``tolerance_m``.
    """

    reason = "depth_discontinuity"

    def __init__(
        self, u: float, v: float, window: int, shape: tuple[int, ...], off_surface: float, tolerance_m: float
    ):
        self.off_surface, self.tolerance_m = off_surface, tolerance_m
        super().__init__(
            u,
            v,
            window,
            shape,
            f"no depth of the surface at pixel (u={u:.1f}, v={v:.1f}): its own depth is invalid and the "
            f"valid depth around its hole straddles a depth edge "
            f"({off_surface:.0%} of it more than {tolerance_m * 100:.1f} cm off one plane), so which "
            f"surface the hole belongs to is unknown; point inside one surface",
        )

    def to_dict(self) -> dict:
        return {**super().to_dict(), "off_surface": self.off_surface, "tolerance_m": self.tolerance_m}


@dataclass(frozen=True)
class DepthSample:
    """A z-depth (metres) and how it was found, for the lifting stage's record.

    ``pixel_valid``: whether the asked pixel's own depth was valid (then ``depth_m`` is the median
    of the first window, ``window_px`` its side and ``valid_px`` its valid pixels, ``hole_px`` 0).
    Otherwise ``window_px`` is the side the window widened to before it found valid depth,
    ``hole_px`` the size of the invalid region around the pixel (within reach) and ``valid_px``
    the ring of valid pixels around it that filled it.
    """

    depth_m: float
    window_px: int
    valid_px: int
    pixel_valid: bool
    hole_px: int = 0

    def to_dict(self) -> dict:
        return {
            "depth_m": self.depth_m,
            "depth_window_px": self.window_px,
            "depth_valid_px": self.valid_px,
            "pixel_depth_valid": self.pixel_valid,
            "depth_hole_px": self.hole_px,
        }


def valid_depth_mask(depth: np.ndarray) -> np.ndarray:
    """Boolean mask of valid depth (finite and > 0 m)."""
    d = np.asarray(depth)
    return np.isfinite(d) & (d > 0)


def sample_depth(
    depth: np.ndarray,
    u: float,
    v: float,
    window: int = 5,
    max_window: int = 41,
    max_hole: int | None = None,
) -> float:
    """Robust z-depth (metres) at continuous pixel ``(u, v)``; :func:`measure_depth` without the record."""
    return measure_depth(depth, u, v, window, max_window, max_hole).depth_m


def measure_depth(
    depth: np.ndarray,
    u: float,
    v: float,
    window: int = 5,
    max_window: int = 41,
    max_hole: int | None = None,
) -> DepthSample:
    """Z-depth (metres) of the surface at continuous pixel ``(u, v)``, and how it was found.

    ``depth`` is ``H x W`` metres. ``(u, v)`` follows the engine's pixel convention (``u`` from
    the left edge, ``v`` from the top; column ``int(u)``, row ``int(v)``). If the pixel's own
    depth is valid, the answer is the median (lower median for even counts) of the valid depth in
    a ``window`` px square (odd; even sizes are rounded up) centred on it, clipped at the image
    border. If it is invalid, the pixel is in a hole (:mod:`.depth_holes`):

    1. a hole holding an all-invalid square of side ``max_hole + 1`` around the pixel (default
       :func:`~.depth_holes.hole_limit_px`) is an object without depth:
       :class:`InvalidDepthRegionError`;
    2. the window doubles (``2w + 1``) until it holds a valid value or would exceed
       ``max_window`` (the last window tried is ``max_window`` itself; none valid:
       :class:`DepthUnavailableError`);
    3. the hole's ring of valid pixels must fit one plane, else :class:`DepthDiscontinuityError`;
       the answer is that plane at the pixel.

    Raises ``ValueError`` if ``(u, v)`` is outside the image or a size is negative or zero.
    """
    d = np.asarray(depth)
    if d.ndim != 2:
        raise ValueError(f"depth must be an H x W array of metres, got shape {d.shape}")
    height, width = d.shape
    if not (math.isfinite(u) and math.isfinite(v)) or not (0 <= u < width and 0 <= v < height):
        raise ValueError(f"pixel (u={u}, v={v}) is outside the {width}x{height} depth image")
    if window < 1 or max_window < 1:
        raise ValueError(f"window sizes must be >= 1 px, got window={window}, max_window={max_window}")
    hole = hole_limit_px(d.shape) if max_hole is None else max_hole
    if hole < 0:
        raise ValueError(f"max_hole must be >= 0 px, got {max_hole}")
    col, row = int(u), int(v)
    valid = valid_depth_mask(d)
    pixel_valid = bool(valid[row, col])
    if not pixel_valid and in_invalid_square(valid, row, col, hole + 1):
        raise InvalidDepthRegionError(u, v, hole, d.shape)
    side = window | 1
    largest = max(side, max_window | 1)
    while True:
        half = side // 2
        rows, cols = slice(max(0, row - half), row + half + 1), slice(max(0, col - half), col + half + 1)
        found = valid[rows, cols]
        if found.any():
            break
        if side >= largest:
            raise DepthUnavailableError(u, v, side, d.shape)
        side = min(2 * side + 1, largest)
    if pixel_valid:
        values = d[rows, cols][found]
        k = (values.size - 1) // 2
        # Lower median: always a depth some pixel really saw, never the mean of two surfaces
        # straddling an edge (which would be a point floating in the air between them).
        return DepthSample(float(np.partition(values, k)[k]), side, int(values.size), True)
    ring_rows, ring_cols, hole_px = hole_ring(valid, row, col, max(half, hole) + 1)
    fill = fill_hole(ring_cols - col, ring_rows - row, d[ring_rows, ring_cols])
    if fill.off_surface > MAX_OFF_SURFACE:
        raise DepthDiscontinuityError(u, v, side, d.shape, fill.off_surface, fill.tolerance_m)
    return DepthSample(fill.depth_m, side, int(ring_rows.size), False, hole_px)

"""Holes in a depth image: which invalid regions are holes in one surface, and the depth that fills them.

Why a module of its own: :mod:`.depth` samples a pixel's depth; this one answers the harder
question it asks when the pixel's own depth is invalid. No segmentation is at hand, so two cues
the depth image carries decide (issue 24, item 5):

- **size**: a hole in a surface is small (a specular glint, a speckle); an object that reads no
  depth at all (glass, matte black) is as large as the object. An invalid region that holds a
  square larger than :func:`hole_limit_px` around the pixel is an object. Outside the image
  counts as invalid, since what the camera does not see cannot vouch for a surface.
- **one surface**: a hole's ring (the valid pixels bordering its invalid region) must fit one
  plane. On a plane, inverse depth is affine in the pixel coordinates, so the fit is linear and
  exact for any tilt; a ring that straddles a depth edge leaves one side off any plane.

The hole is then filled with that plane at the pixel, not the ring's median: near a hole's edge the
ring is one-sided, and a median of one side of a tilted plane is off by its slope. The value is
clamped to the depths the fitting pixels saw, so it never leaves the surface's own range. Depth is
metres; pixels are ``(row, col)`` array indices here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HOLE_FRACTION = 15 / 640
"""The widest hole filled, as a fraction of the image's longer side (15 px at 640 px).

Issue 24, item 5 set the two sides: holes up to 15x15 px in one surface must keep lifting within a
few mm, a 40x40 px object that reads no depth must fail. Any limit between separates them; the
smallest is chosen because filling an object from its background misses by decimetres, while
refusing a hole only fails the lifting stage (the snap or a re-ask can recover). It scales with the
image because a hole or an object covers a share of the view, not a number of pixels."""

SURFACE_TOLERANCE_M = 0.01
SURFACE_TOLERANCE_REL = 0.02
"""A ring pixel is on the fitted plane if within ``0.01 m + 2 %`` of the ring's median depth: above
a depth camera's noise (about 1 % at 2 m), below the few cm that separate an object from what it
stands on or in front of."""

MAX_OFF_SURFACE = 0.1
"""The largest share of a ring's pixels that may lie off the fitted plane: a flying pixel or a
sliver of background is outvoted, a ring a fifth or more on another surface is not."""


@dataclass(frozen=True)
class HoleFill:
    """The depth (m) a hole's ring gives at the pixel, the share of the ring off its plane and the
    tolerance (m) that decided "off"."""

    depth_m: float
    off_surface: float
    tolerance_m: float


def hole_limit_px(shape: tuple[int, ...]) -> int:
    """The widest hole (px a side) filled in an image of ``shape`` (H, W): see ``HOLE_FRACTION``."""
    return max(1, round(HOLE_FRACTION * max(shape[0], shape[1])))


def in_invalid_square(valid: np.ndarray, row: int, col: int, side: int) -> bool:
    """Whether some ``side`` x ``side`` square holding pixel ``(row, col)`` is all invalid.

    ``valid`` is the image's validity mask; outside the image counts as invalid. Checked on the
    ``(2 side - 1)^2`` patch around the pixel with an integral image, so the cost does not depend on
    the size of the region."""
    if side <= 1:
        return not bool(valid[row, col])
    height, width = valid.shape
    reach = side - 1
    invalid = np.ones((2 * reach + 1, 2 * reach + 1), dtype=np.int32)
    top, bottom = max(0, row - reach), min(height, row + reach + 1)
    left, right = max(0, col - reach), min(width, col + reach + 1)
    invalid[top - row + reach : bottom - row + reach, left - col + reach : right - col + reach] = ~valid[
        top:bottom, left:right
    ]
    total = np.zeros((invalid.shape[0] + 1, invalid.shape[1] + 1), dtype=np.int64)
    total[1:, 1:] = invalid.cumsum(0).cumsum(1)
    # The square whose top-left corner is (i, j) of the patch holds its centre for i, j in [0, reach].
    sums = total[side:, side:] - total[:-side, side:] - total[side:, :-side] + total[:-side, :-side]
    return bool((sums == side * side).any())


def hole_ring(valid: np.ndarray, row: int, col: int, reach: int) -> tuple[np.ndarray, np.ndarray, int]:
    """The ring of the hole at invalid pixel ``(row, col)``: ``(rows, cols, hole_px)``.

    The hole is the 8-connected invalid region holding the pixel, within ``reach`` px of it (a long
    thin band is judged by its part near the pixel); the ring is the valid pixels 8-adjacent to it.
    ``rows, cols`` index the image; ``hole_px`` counts the hole's pixels within reach."""
    import cv2

    height, width = valid.shape
    top, bottom = max(0, row - reach), min(height, row + reach + 1)
    left, right = max(0, col - reach), min(width, col + reach + 1)
    patch = valid[top:bottom, left:right]
    _, labels = cv2.connectedComponents((~patch).astype(np.uint8), connectivity=8)
    hole = labels == labels[row - top, col - left]
    grown = cv2.dilate(hole.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    rows, cols = np.nonzero(grown & patch)
    return rows + top, cols + left, int(hole.sum())


def fill_hole(dx: np.ndarray, dy: np.ndarray, z: np.ndarray) -> HoleFill:
    """Fill a hole from its ring: pixels at offsets ``dx, dy`` (px, from the hole's pixel) with
    valid depths ``z`` (m, at least one).

    The plane is fitted to inverse depth, trimmed (refit on the better-fitting half, three times)
    so a stray pixel does not tilt it; fewer than 3 pixels are compared to their median instead."""
    z = np.asarray(z, dtype=np.float64)
    median = float(np.median(z))
    tolerance = SURFACE_TOLERANCE_M + SURFACE_TOLERANCE_REL * median
    if z.size < 3:
        on = np.abs(z - median) <= tolerance
        return HoleFill(_lower_median(z[on] if on.any() else z), float(np.mean(~on)), tolerance)
    design = np.column_stack([dx, dy, np.ones(z.size)]).astype(np.float64)
    target = median / z  # inverse depth scaled to about 1, so any metric scale is well conditioned
    keep = np.ones(z.size, dtype=bool)
    residual = np.zeros(z.size)
    coef = np.array([0.0, 0.0, 1.0])
    with np.errstate(all="ignore"):
        for _ in range(3):
            try:
                coef = np.linalg.lstsq(design[keep], target[keep], rcond=None)[0]
            except np.linalg.LinAlgError:
                return HoleFill(median, 1.0, tolerance)
            fitted = median / (design @ coef)
            residual = np.where(np.isfinite(fitted) & (fitted > 0), np.abs(z - fitted), np.inf)
            keep = residual <= np.partition(residual, z.size // 2)[z.size // 2]
        on = residual <= tolerance
        at_pixel = median / coef[2]
    if not on.any():
        return HoleFill(_lower_median(z), 1.0, tolerance)
    seen = z[on]
    if not (np.isfinite(at_pixel) and at_pixel > 0):  # the plane turns away before the pixel
        return HoleFill(_lower_median(seen), float(np.mean(~on)), tolerance)
    depth = float(np.clip(at_pixel, seen.min(), seen.max()))
    return HoleFill(depth, float(np.mean(~on)), tolerance)


def _lower_median(values: np.ndarray) -> float:
    """Lower median: always a depth some pixel really saw, never the mean of two."""
    k = (values.size - 1) // 2
    return float(np.partition(values, k)[k])

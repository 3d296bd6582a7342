"""Robust depth at a pixel: the median of valid depth in a small window, widened until something is valid.

A model's affordance pixel often lands on a silhouette edge or a depth hole (glass, a black
screen, the far clip). One pixel's depth is then noise or invalid; the median of a small window
is the value of the surface most of the window sees, and widening the window only when nothing is
valid keeps the answer local. Depth is metric z-depth in metres; 0, NaN and inf are invalid
(DESIGN conventions).
"""

from __future__ import annotations

import math

import numpy as np

from unilm_nav.errors import UserError


class DepthUnavailableError(UserError, ValueError):
    """No valid depth near a pixel, even in the widest window tried.

    ``u, v`` is the continuous pixel asked about; ``window`` the side (pixels) of the largest
    square window that was searched.
    """

    def __init__(self, u: float, v: float, window: int, shape: tuple[int, ...]):
        self.u, self.v, self.window = u, v, window
        super().__init__(
            f"no valid depth (finite and > 0 m) at pixel (u={u:.1f}, v={v:.1f}) in any window up to "
            f"{window}x{window} px of the {shape[1]}x{shape[0]} depth image; pick a pixel on a surface "
            f"the depth camera sees, or pass a larger max_window"
        )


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
) -> float:
    """Median (lower median for even counts) valid z-depth (metres) in a square window centred on continuous pixel ``(u, v)``.

    ``depth`` is ``H x W`` metres. ``(u, v)`` follows the engine's pixel convention (``u`` from
    the left edge, ``v`` from the top; column ``int(u)``, row ``int(v)``). The window starts at
    ``window`` px a side (odd; even sizes are rounded up) and doubles (``2w + 1``) until it holds
    a valid value or would exceed ``max_window``; the last window tried is ``max_window`` itself.
    Windows are clipped at the image border. Raises :class:`DepthUnavailableError` if nothing
    valid is found, and ``ValueError`` if ``(u, v)`` is outside the image.
    """
    d = np.asarray(depth)
    if d.ndim != 2:
        raise ValueError(f"depth must be an H x W array of metres, got shape {d.shape}")
    height, width = d.shape
    if not (math.isfinite(u) and math.isfinite(v)) or not (0 <= u < width and 0 <= v < height):
        raise ValueError(f"pixel (u={u}, v={v}) is outside the {width}x{height} depth image")
    if window < 1 or max_window < 1:
        raise ValueError(f"window sizes must be >= 1 px, got window={window}, max_window={max_window}")
    col, row = int(u), int(v)
    side = window | 1
    largest = max(side, max_window | 1)
    while True:
        half = side // 2
        patch = d[max(0, row - half) : row + half + 1, max(0, col - half) : col + half + 1]
        valid = patch[valid_depth_mask(patch)]
        if valid.size:
            # Lower median: always a depth some pixel really saw, never the mean of two surfaces
            # straddling an edge (which would be a point floating in the air between them).
            k = (valid.size - 1) // 2
            return float(np.partition(valid, k)[k])
        if side >= largest:
            raise DepthUnavailableError(u, v, side, d.shape)
        side = min(2 * side + 1, largest)

"""A 2D occupancy grid of the floor in the world frame: the one grid type of the project.

Built from a generated scene's metadata (``data_gen.scenes.occupancy_grid``) or from the K depth
images (``engine.pose_check.grid_from_depth``); read by footprint checks, the planner
(``data_gen.navigation``) and labelling.

Layout: ``occupied[row, col]``; rows go along world +y and columns along +x; ``origin`` is the world
``(x, y)`` (metres) of the *corner* of cell ``(0, 0)``, so cell ``(row, col)`` spans
``x in origin_x + [col, col + 1) * resolution`` and ``y in origin_y + [row, row + 1) * resolution``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class OccupancyGrid:
    """``occupied`` H x W bool; ``origin`` world (x, y) of cell (0, 0)'s corner (m); ``resolution`` m/cell.

    Outside the grid nothing is known. The two point queries say what they assume there:
    ``is_occupied`` answers False (unknown counts as free, what a check against a *seen* obstacle
    map wants) and ``is_free`` answers False (unknown counts as blocked, what a planner wants).
    """

    occupied: np.ndarray
    origin: tuple[float, float]
    resolution: float

    def __post_init__(self) -> None:
        occupied = np.asarray(self.occupied, dtype=bool)
        if occupied.ndim != 2:
            raise ValueError(f"OccupancyGrid.occupied must be H x W, got shape {occupied.shape}")
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"OccupancyGrid.resolution must be > 0 m per cell, got {self.resolution!r}")
        object.__setattr__(self, "occupied", occupied)
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))
        object.__setattr__(self, "resolution", float(self.resolution))

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns)."""
        return self.occupied.shape  # type: ignore[return-value]

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """(row, column) of the cell containing world point (x, y) m; may lie outside the grid."""
        return (
            math.floor((y - self.origin[1]) / self.resolution),
            math.floor((x - self.origin[0]) / self.resolution),
        )

    def cells_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised :meth:`cell_of`: rows and columns (int arrays) of N x 2 world points."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        rows = np.floor((xy[:, 1] - self.origin[1]) / self.resolution).astype(np.int64)
        cols = np.floor((xy[:, 0] - self.origin[0]) / self.resolution).astype(np.int64)
        return rows, cols

    def inside(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Which (row, column) pairs index a cell of the grid."""
        h, w = self.shape
        return (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)

    def occupied_at(self, xy: np.ndarray, outside: bool) -> np.ndarray:
        """Per world point (N x 2, m): whether its cell is occupied; ``outside`` for points off the grid."""
        rows, cols = self.cells_of(xy)
        ok = self.inside(rows, cols)
        result = np.full(len(rows), bool(outside))
        result[ok] = self.occupied[rows[ok], cols[ok]]
        return result

    def is_occupied(self, x: float, y: float) -> bool:
        """True for an occupied cell; False for free cells and for points outside the grid."""
        return bool(self.occupied_at(np.array([[x, y]]), outside=False)[0])

    def is_free(self, x: float, y: float) -> bool:
        """True for a free cell inside the grid; False for occupied cells and points outside it."""
        return not bool(self.occupied_at(np.array([[x, y]]), outside=True)[0])

    def cell_centre(self, row: int, col: int) -> tuple[float, float]:
        """World (x, y) m of the centre of cell (row, col)."""
        return (
            self.origin[0] + (col + 0.5) * self.resolution,
            self.origin[1] + (row + 0.5) * self.resolution,
        )

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """World x (W,) and y (H,) of the cell centres, m."""
        h, w = self.shape
        xs = self.origin[0] + (np.arange(w) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(h) + 0.5) * self.resolution
        return xs, ys

    def with_occupied(self, occupied: np.ndarray) -> OccupancyGrid:
        """The same cells with another occupancy (e.g. inflated by a robot radius)."""
        if np.shape(occupied) != self.shape:
            raise ValueError(f"OccupancyGrid.with_occupied: shape {np.shape(occupied)} != grid {self.shape}")
        return OccupancyGrid(occupied, self.origin, self.resolution)


def footprint_points(length: float, width: float, margin: float, step: float) -> np.ndarray:
    """P x 2 sample points (m, base frame: x forward, y left) covering a ``length`` x ``width``
    rectangle centred on the base origin and grown by ``margin``, at most ``step`` apart (edges
    included), so every cell of size >= 2 * step the rectangle touches holds a sample."""
    half_l, half_w = length / 2 + margin, width / 2 + margin
    nx = max(2, math.ceil(2 * half_l / step) + 1)
    ny = max(2, math.ceil(2 * half_w / step) + 1)
    a, b = np.meshgrid(np.linspace(-half_l, half_l, nx), np.linspace(-half_w, half_w, ny), indexing="ij")
    return np.stack([a.ravel(), b.ravel()], axis=1)


def footprints_collide(
    grid: OccupancyGrid,
    poses: np.ndarray,
    length: float,
    width: float,
    margin: float = 0.02,
    outside_occupied: bool = False,
    step: float | None = None,
) -> np.ndarray:
    """For N world base poses ``(x, y, theta)`` (m, rad): whether the footprint rectangle (``length``
    along base x, ``width`` along y, grown by ``margin`` m) covers an occupied cell. Cells off the grid
    count as ``outside_occupied``. Samples are ``step`` m apart (half a cell by default, so no touched
    cell is missed; a whole cell misses at most the corner of a cell the rectangle grazes, fine for
    grids whose obstacles were grown by half a cell)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    local = footprint_points(length, width, margin, grid.resolution / 2 if step is None else step)
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    wx = poses[:, 0:1] + c * local[None, :, 0] - s * local[None, :, 1]
    wy = poses[:, 1:2] + s * local[None, :, 0] + c * local[None, :, 1]
    hits = grid.occupied_at(np.stack([wx.ravel(), wy.ravel()], axis=1), outside=outside_occupied)
    return hits.reshape(len(poses), -1).any(axis=1)


def clearance_map(grid: OccupancyGrid, outside_occupied: bool = True) -> np.ndarray:
    """H x W float32: metres from each cell centre to the nearest occupied cell's edge (0 on occupied
    cells). ``outside_occupied``: whether the space beyond the grid counts as occupied (a scene's
    true map, where nothing is known beyond the room) or free (a map built from depth views, whose
    edge is only where the views stopped)."""
    import cv2

    free = np.full((grid.shape[0] + 2, grid.shape[1] + 2), 0 if outside_occupied else 1, dtype=np.uint8)
    free[1:-1, 1:-1] = ~grid.occupied
    cells = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    return np.where(grid.occupied, 0.0, np.maximum(cells - 0.5, 0.0) * grid.resolution).astype(np.float32)

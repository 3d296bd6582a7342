"""Collision-free paths for a round robot base on an occupancy grid: inflate, search, smooth.

Pure functions of an ``OccupancyGrid`` (``unilm_nav.engine.geometry.occupancy``), world frame, metres.
Used by episode generation (the object-navigation approach), labelling (is a base pose reachable
from a view's pose, and how far) and evaluation (driving to a goal pose).

The robot is a disc of ``radius`` m (``RobotConfig.agent_radius``): a cell is traversable when its
*clearance* (distance from its centre to the nearest occupied cell, minus half a cell, so measured
to that cell's edge rather than its centre) is at least ``radius``; cells off the grid are blocked.
Search is Dijkstra / A* over the 8-connected cells (steps of 1 and sqrt 2 cells; a diagonal step
needs both cells it cuts past to be traversable), so path lengths are within ~8 % of Euclidean
in open space. ``plan_path`` then shortcuts the cell path wherever the straight segment stays on
traversable cells, which removes the staircase.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from unilm_nav.engine.geometry.occupancy import OccupancyGrid, clearance_map  # noqa: F401  (the planner's clearances)

_SQRT2 = math.sqrt(2.0)


class NoPathError(ValueError):
    """No collision-free path exists; ``reason`` says which end is blocked or that they are apart."""

    def __init__(self, reason: str, start_xy, goal_xy, radius: float):
        self.reason, self.radius = reason, float(radius)
        self.start_xy = tuple(float(v) for v in start_xy)
        self.goal_xy = tuple(float(v) for v in goal_xy)
        super().__init__(
            f"no path from ({self.start_xy[0]:.2f}, {self.start_xy[1]:.2f}) to "
            f"({self.goal_xy[0]:.2f}, {self.goal_xy[1]:.2f}) m for a {radius:.2f} m robot radius: {reason}"
        )


@dataclass(frozen=True)
class Path:
    """A collision-free path: ``waypoints`` N x 2 world (x, y) m from start to goal (both exact, N >= 2)
    and its ``length`` in metres (sum of segment lengths)."""

    waypoints: np.ndarray
    length: float

    def point_at(self, s: float) -> tuple[np.ndarray, float]:
        """World (x, y) at arc length ``s`` m from the start (clamped to the path) and the heading
        (rad, CCW from world x) of the segment it lies on."""
        pts = self.waypoints
        seg = np.diff(pts, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        s = float(np.clip(s, 0.0, self.length))
        cumulative = np.concatenate([[0.0], np.cumsum(lengths)])
        i = int(np.clip(np.searchsorted(cumulative, s, side="right") - 1, 0, len(lengths) - 1))
        t = 0.0 if lengths[i] == 0 else (s - cumulative[i]) / lengths[i]
        return pts[i] + t * seg[i], float(math.atan2(seg[i, 1], seg[i, 0]))


def traversable(grid: OccupancyGrid, radius: float) -> np.ndarray:
    """H x W bool: cells a disc of ``radius`` m can be centred on (clearance >= radius)."""
    if radius < 0:
        raise ValueError(f"robot radius must be >= 0 m, got {radius}")
    return clearance_map(grid) >= radius


def inflate(grid: OccupancyGrid, radius: float) -> OccupancyGrid:
    """The grid with every cell a ``radius`` m disc cannot be centred on marked occupied."""
    return grid.with_occupied(~traversable(grid, radius))


def _cell(grid: OccupancyGrid, xy) -> tuple[int, int]:
    return grid.cell_of(float(xy[0]), float(xy[1]))


def _check_end(grid: OccupancyGrid, free: np.ndarray, xy, name: str, start, goal, radius: float):
    r, c = _cell(grid, xy)
    if not (0 <= r < free.shape[0] and 0 <= c < free.shape[1]):
        raise NoPathError(f"the {name} is outside the map", start, goal, radius)
    if not free[r, c]:
        raise NoPathError(f"the {name} is closer than {radius:.2f} m to an obstacle", start, goal, radius)
    return r, c


def reachable(grid: OccupancyGrid, start_xy, goal_xy, radius: float) -> bool:
    """Whether a collision-free path for a ``radius`` m disc joins the two world points (m): both
    traversable and in one 8-connected component of traversable cells."""
    import cv2

    free = traversable(grid, radius)
    try:
        rs, cs = _check_end(grid, free, start_xy, "start", start_xy, goal_xy, radius)
        rg, cg = _check_end(grid, free, goal_xy, "goal", start_xy, goal_xy, radius)
    except NoPathError:
        return False
    _, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=8)
    return bool(labels[rs, cs] == labels[rg, cg])


def _neighbours(width: int) -> tuple[tuple[int, float, int, int], ...]:
    """Flat-index offsets on a grid padded by one cell: (offset, cost in cells, the two orthogonal
    offsets a diagonal step cuts past, or 0, 0)."""
    w = width
    return (
        (-w, 1.0, 0, 0),
        (w, 1.0, 0, 0),
        (-1, 1.0, 0, 0),
        (1, 1.0, 0, 0),
        (-w - 1, _SQRT2, -w, -1),
        (-w + 1, _SQRT2, -w, 1),
        (w - 1, _SQRT2, w, -1),
        (w + 1, _SQRT2, w, 1),
    )


def _search(free: np.ndarray, sources, goal: tuple[int, int] | None, max_cells: float):
    """Dijkstra (A* with the octile heuristic when ``goal`` is given) from ``sources`` (row, col) over
    ``free`` cells. Returns the padded flat distance list (cells), parents, and the padded width."""
    h, w = free.shape
    width = w + 2
    padded = np.zeros((h + 2, width), dtype=bool)
    padded[1:-1, 1:-1] = free
    ok = padded.ravel().tolist()
    dist = [math.inf] * len(ok)
    parent = [-1] * len(ok)
    goal_index = None if goal is None else (goal[0] + 1) * width + goal[1] + 1
    gr, gc = (goal[0] + 1, goal[1] + 1) if goal is not None else (0, 0)

    def heuristic(i: int) -> float:
        if goal_index is None:
            return 0.0
        dr, dc = abs(i // width - gr), abs(i % width - gc)
        return max(dr, dc) + (_SQRT2 - 1.0) * min(dr, dc)

    heap = []
    for r, c in sources:
        i = (r + 1) * width + c + 1
        if ok[i] and dist[i] > 0.0:
            dist[i] = 0.0
            heap.append((heuristic(i), 0.0, i))
    heapq.heapify(heap)
    steps = _neighbours(width)
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        _, d, i = pop(heap)
        if d > dist[i]:
            continue
        if i == goal_index or d > max_cells:
            break
        for offset, cost, a, b in steps:
            j = i + offset
            if not ok[j] or (a and not (ok[i + a] and ok[i + b])):
                continue
            nd = d + cost
            if nd < dist[j]:
                dist[j], parent[j] = nd, i
                push(heap, (nd + heuristic(j) if goal_index is not None else nd, nd, j))
    return dist, parent, width


def path_length_field(
    grid: OccupancyGrid, sources_xy, radius: float, max_length: float = math.inf
) -> np.ndarray:
    """H x W float64: shortest collision-free path length (m) from the nearest of ``sources_xy``
    (N x 2 world points) to each cell centre, for a ``radius`` m disc; inf where unreachable or
    beyond ``max_length`` m. Sources on untraversable cells are ignored."""
    free = traversable(grid, radius)
    cells = []
    for xy in np.asarray(sources_xy, dtype=np.float64).reshape(-1, 2):
        r, c = _cell(grid, xy)
        if 0 <= r < free.shape[0] and 0 <= c < free.shape[1] and free[r, c]:
            cells.append((r, c))
    if not cells:
        return np.full(grid.shape, np.inf)
    dist, _, width = _search(free, cells, None, max_length / grid.resolution)
    field = np.asarray(dist).reshape(grid.shape[0] + 2, width)[1:-1, 1:-1] * grid.resolution
    field[field > max_length] = np.inf
    return field


def segment_is_free(free: np.ndarray, grid: OccupancyGrid, a, b) -> bool:
    """Whether every cell the straight segment a -> b (world m) passes over is traversable in
    ``free`` (samples a quarter cell apart)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    n = max(2, math.ceil(float(np.hypot(*(b - a))) / (grid.resolution / 4)) + 1)
    points = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    rows, cols = grid.cells_of(points)
    inside = grid.inside(rows, cols)
    return bool(inside.all() and free[rows, cols].all())


def _shortcut(free: np.ndarray, grid: OccupancyGrid, points: np.ndarray) -> np.ndarray:
    """Greedy string pulling: from each kept point jump to the farthest later point in straight sight."""
    kept = [0]
    while kept[-1] < len(points) - 1:
        i = kept[-1]
        j = len(points) - 1
        while j > i + 1 and not segment_is_free(free, grid, points[i], points[j]):
            j -= 1
        kept.append(j)
    return points[kept]


def plan_path(grid: OccupancyGrid, start_xy, goal_xy, radius: float, *, smooth: bool = True) -> Path:
    """Shortest 8-connected path for a ``radius`` m disc from ``start_xy`` to ``goal_xy`` (world m),
    shortcut when ``smooth``; raises ``NoPathError`` naming the blocked end or the disconnection."""
    free = traversable(grid, radius)
    start = _check_end(grid, free, start_xy, "start", start_xy, goal_xy, radius)
    goal = _check_end(grid, free, goal_xy, "goal", start_xy, goal_xy, radius)
    dist, parent, width = _search(free, [start], goal, math.inf)
    goal_index = (goal[0] + 1) * width + goal[1] + 1
    if math.isinf(dist[goal_index]):
        raise NoPathError("they are in different free regions of the map", start_xy, goal_xy, radius)
    cells = []
    i = goal_index
    while i != -1:
        cells.append((i // width - 1, i % width - 1))
        i = parent[i]
    cells.reverse()
    points = np.array([grid.cell_centre(r, c) for r, c in cells], dtype=np.float64)
    points[0], points[-1] = np.asarray(start_xy, dtype=np.float64), np.asarray(goal_xy, dtype=np.float64)
    if len(points) == 1:
        points = np.stack([points[0], np.asarray(goal_xy, dtype=np.float64)])
    if smooth:
        points = _shortcut(free, grid, points)
    lengths = np.hypot(*np.diff(points, axis=0).T)
    return Path(waypoints=points, length=float(lengths.sum()))

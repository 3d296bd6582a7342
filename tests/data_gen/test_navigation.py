"""The planner on hand-made grids: it finds the gap, never crosses an inflated cell, reports why it
fails, and its distance field agrees with its paths."""

from __future__ import annotations

import math

import numpy as np
import pytest
from unilm_nav.data_gen import navigation
from unilm_nav.data_gen.navigation import NoPathError
from unilm_nav.engine.geometry.occupancy import OccupancyGrid, footprints_collide

RES = 0.05


def _room_with_wall(gap: bool = True) -> OccupancyGrid:
    """4 x 3 m room, walls all round, an inner wall at x = 2 m with a 1 m gap at y in [1, 2] m."""
    occupied = np.zeros((60, 80), dtype=bool)
    occupied[0, :] = occupied[-1, :] = occupied[:, 0] = occupied[:, -1] = True
    occupied[:, 39:41] = True
    if gap:
        occupied[20:40, 39:41] = False
    return OccupancyGrid(occupied, (0.0, 0.0), RES)


def test_path_goes_through_the_gap_and_stays_clear():
    grid = _room_with_wall()
    path = navigation.plan_path(grid, (0.5, 0.5), (3.5, 0.5), radius=0.2)
    assert np.allclose(path.waypoints[0], (0.5, 0.5)) and np.allclose(path.waypoints[-1], (3.5, 0.5))
    assert any(1.0 <= y <= 2.0 for x, y in path.waypoints if 1.8 < x < 2.2) or len(path.waypoints) > 2
    free = navigation.traversable(grid, 0.2)
    for a, b in zip(path.waypoints, path.waypoints[1:]):
        assert navigation.segment_is_free(free, grid, a, b)
    crossing = [p for p in np.linspace(0, path.length, 400) if 1.95 < path.point_at(p)[0][0] < 2.05]
    assert crossing and all(1.2 <= path.point_at(s)[0][1] <= 1.8 for s in crossing)  # gap minus the radius
    straight = math.dist((0.5, 0.5), (3.5, 0.5))
    assert straight < path.length < straight + 2.5


def test_no_path_errors_say_why():
    grid = _room_with_wall(gap=False)
    with pytest.raises(NoPathError, match="different free regions"):
        navigation.plan_path(grid, (0.5, 0.5), (3.5, 0.5), radius=0.2)
    assert not navigation.reachable(grid, (0.5, 0.5), (3.5, 0.5), 0.2)
    with pytest.raises(NoPathError, match="start is closer than 0.20 m"):
        navigation.plan_path(grid, (1.9, 0.5), (0.5, 0.5), radius=0.2)
    with pytest.raises(NoPathError, match="goal is outside the map"):
        navigation.plan_path(grid, (0.5, 0.5), (9.0, 0.5), radius=0.2)
    open_grid = _room_with_wall()
    assert navigation.reachable(open_grid, (0.5, 0.5), (3.5, 0.5), 0.2)
    assert not navigation.reachable(open_grid, (0.5, 0.5), (3.5, 0.5), 0.6)  # the gap is 1 m wide


def test_clearance_and_inflation():
    grid = _room_with_wall()
    clearance = navigation.clearance_map(grid)
    assert clearance[grid.cell_of(0.5, 1.5)] == pytest.approx(
        0.45, abs=0.03
    )  # 0.5 m from the west wall's edge
    assert clearance[grid.occupied].max() == 0.0
    inflated = navigation.inflate(grid, 0.3)
    assert inflated.occupied.sum() > grid.occupied.sum()
    assert inflated.is_occupied(0.3, 1.5) and not inflated.is_occupied(0.6, 1.5)


def test_distance_field_matches_path_lengths():
    grid = _room_with_wall()
    field = navigation.path_length_field(grid, [(0.5, 0.5)], radius=0.2)
    for goal in [(3.5, 0.5), (1.0, 2.5), (3.0, 2.0)]:
        path = navigation.plan_path(grid, (0.5, 0.5), goal, radius=0.2, smooth=False)
        assert field[grid.cell_of(*goal)] == pytest.approx(path.length, abs=0.1)
    assert (
        navigation.plan_path(grid, (0.5, 0.5), (3.5, 0.5), 0.2).length <= field[grid.cell_of(3.5, 0.5)] + 0.1
    )
    blocked = navigation.path_length_field(_room_with_wall(gap=False), [(0.5, 0.5)], radius=0.2)
    assert np.isinf(blocked[grid.cell_of(3.5, 0.5)])


def test_vectorised_footprint_check_matches_the_engine_check():
    from unilm_nav.engine.pose_check import footprint_collides

    grid = _room_with_wall()
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(0, 4, 200), rng.uniform(0, 3, 200), rng.uniform(-3, 3, 200)])
    batch = footprints_collide(grid, poses, 0.6, 0.4, 0.02)
    single = [footprint_collides(grid, tuple(p), 0.6, 0.4) for p in poses]
    assert batch.tolist() == single and 0 < batch.sum() < len(poses)


def test_one_occupancy_grid_type_in_the_project():
    from unilm_nav.data_gen.scenes import OccupancyGrid as ScenesGrid
    from unilm_nav.data_gen.scenes import build_scene, occupancy_grid
    from unilm_nav.engine import pose_check
    from unilm_nav.engine.geometry import OccupancyGrid as GeometryGrid

    assert ScenesGrid is GeometryGrid is OccupancyGrid is pose_check.OccupancyGrid
    grid = occupancy_grid(build_scene("room", 0, 0).info)
    assert isinstance(grid, OccupancyGrid)
    row, col = grid.cell_of(0.0, 0.0)
    x, y = grid.cell_centre(row, col)
    assert abs(x) <= grid.resolution / 2 and abs(y) <= grid.resolution / 2
    assert grid.is_free(0.0, 0.0) and not grid.is_occupied(0.0, 0.0)
    assert not grid.is_free(100.0, 0.0) and not grid.is_occupied(100.0, 0.0)  # off the grid: unknown

"""A 2D occupancy grid of the floor, as a pure function of ``SceneInfo`` (no rendering, no MuJoCo).

Occupied: walls, receptacle footprints, obstacles and anything standing on the floor (floor
clutter). Objects on surfaces are inside their receptacle's footprint already. Marking is
conservative: a cell counts as occupied if any footprint touches it (each rectangle is grown by half
a cell diagonal before testing cell centres), which is what a collision check of a base wants.
The grid type is the engine's ``OccupancyGrid`` (``unilm_nav.engine.geometry.occupancy``); it spans
the room including its walls, so everything off the grid is outside the walls.
"""

from __future__ import annotations

import numpy as np
from unilm_nav.engine.geometry.occupancy import OccupancyGrid

from .types import FLOOR, Entity, Scene, SceneInfo


def blocks_floor(entity: Entity) -> bool:
    """Whether an entity stands on the floor in the way of a robot base."""
    if entity.footprint is None:
        return False
    if entity.role in ("structure", "receptacle", "obstacle"):
        return True
    return entity.support == FLOOR


def occupancy_grid(scene: SceneInfo | Scene, resolution: float = 0.05) -> OccupancyGrid:
    """Grid over the room including its walls, from a ``SceneInfo`` (or a ``Scene``, using its info);
    see the module docstring for what counts as occupied."""
    if resolution <= 0:
        raise ValueError(f"occupancy_grid: resolution must be > 0 m, got {resolution}")
    scene = scene.info if isinstance(scene, Scene) else scene
    room = scene.room
    t = room.wall_thickness
    origin = (room.x_min - t, room.y_min - t)
    w = int(np.ceil((room.x_max - room.x_min + 2 * t) / resolution))
    h = int(np.ceil((room.y_max - room.y_min + 2 * t) / resolution))
    grid = OccupancyGrid(np.zeros((h, w), dtype=bool), origin, float(resolution))
    occupied = grid.occupied  # filled in place: the dataclass is frozen, its array is not
    xs, ys = grid.cell_centres()
    grow = resolution * np.sqrt(0.5)
    for entity in scene.entities:
        if not blocks_floor(entity):
            continue
        rect = entity.footprint.grown(grow)
        corners = rect.corners()
        # Only test the cells inside the rectangle's bounding box.
        j0, j1 = np.searchsorted(xs, [corners[:, 0].min(), corners[:, 0].max()])
        i0, i1 = np.searchsorted(ys, [corners[:, 1].min(), corners[:, 1].max()])
        if j1 <= j0 or i1 <= i0:
            continue
        gx, gy = np.meshgrid(xs[j0:j1], ys[i0:i1])
        inside = rect.contains(np.stack([gx.ravel(), gy.ravel()], axis=1)).reshape(gx.shape)
        occupied[i0:i1, j0:j1] |= inside
    return grid

"""Procedural last-mile scenes: rooms with receptacles, objects, anchors and obstacles, built with
``mujoco.MjSpec`` from ``(family, generator_version, base_seed, index)``.

Start here:
- ``build_scene(family, base_seed, index)`` -> ``Scene`` (spec, model, settled data, ``SceneInfo``);
- ``list_families()`` / ``get_family(name)``: the registry (``registry.py``);
- ``SceneInfo`` and its ``Entity``/``Surface``/``Rect2D`` values (``types.py``): metadata for labellers;
- ``occupancy_grid(info, resolution)`` (``occupancy.py``): a pure function of ``SceneInfo``.

How a scene is made: ``layout`` + ``tabletop`` plan placements (structure randomisation, pure numpy)
from the shape builders in ``furniture``/``objects``/``landmarks``/``obstacles`` listed in
``catalog``; ``builder`` writes the ``MjSpec`` and holds the state hook; ``generate`` ties them
together. Rendering is ``unilm_nav.data_gen.render``; ``preview.contact_sheet`` draws a few scenes.
Importing this package imports neither MuJoCo nor a GL context.
"""

from .occupancy import OccupancyGrid, occupancy_grid
from .registry import GENERATOR_VERSION, build_scene, get_family, list_families
from .types import FLOOR, ROLES, Entity, Rect2D, RoomInfo, Scene, SceneInfo, Surface

__all__ = [
    "FLOOR",
    "GENERATOR_VERSION",
    "ROLES",
    "Entity",
    "OccupancyGrid",
    "Rect2D",
    "RoomInfo",
    "Scene",
    "SceneInfo",
    "Surface",
    "build_scene",
    "get_family",
    "list_families",
    "occupancy_grid",
]

"""One scene from ``(family config, base_seed, index)``: plan the layout, build and compile the spec,
settle the state, snapshot ``SceneInfo``. All randomness comes from one generator,
``np.random.default_rng([base_seed, index])``, consumed in a fixed order (structure, then state), so
the same seed gives the same spec XML, the same state and the same pixels.
"""

from __future__ import annotations

import numpy as np

from .builder import build_spec, randomize_state
from .families import FamilyConfig
from .layout import plan_layout
from .parts import rgba
from .placement import Layout
from .registry import GENERATOR_VERSION
from .types import Entity, Rect2D, Scene, SceneInfo


def _yaw_of(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def snapshot_info(
    cfg: FamilyConfig,
    base_seed: int,
    index: int,
    layout: Layout,
    parts_of: dict[str, tuple[list[str], Rect2D | None]],
    model,
    data,
) -> SceneInfo:
    """Metadata read from the compiled model and its current (settled) state."""
    import mujoco

    entities: list[Entity] = []
    geom_entity = np.full(model.ngeom, -1, dtype=np.int64)
    by_name = {p.name: p for p in layout.placements}
    room_rgba = {"floor": layout.room.floor_colour, "ceiling": "white"}
    for name, (geom_names, footprint) in parts_of.items():
        geom_ids = tuple(int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g)) for g in geom_names)
        geom_entity[list(geom_ids)] = len(entities)
        item = by_name.get(name)
        if item is None:  # room structure, part of the world body
            colour = room_rgba.get(name, layout.room.wall_colour)
            half = (
                (0.0, 0.0, 0.0) if footprint is None else (*footprint.half_size, layout.room.wall_height / 2)
            )
            centre = (
                (0.0, 0.0, 0.0) if footprint is None else (*footprint.centre, layout.room.wall_height / 2)
            )
            half, centre = tuple(float(v) for v in half), tuple(float(v) for v in centre)
            entities.append(
                Entity(
                    name,
                    "structure",
                    name.split("_")[0],
                    colour,
                    rgba(colour),
                    "world",
                    0,
                    tuple(geom_names),
                    geom_ids,
                    centre,
                    (1.0, 0.0, 0.0, 0.0),
                    0.0,
                    half,
                    footprint=footprint,
                )
            )
            continue
        body_id = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name))
        pos = tuple(float(v) for v in data.xpos[body_id])
        quat = tuple(float(v) for v in data.xquat[body_id])
        yaw = _yaw_of(np.asarray(quat))
        if item.role in ("object", "anchor"):
            footprint = Rect2D((pos[0], pos[1]), item.shape.half_extents[:2], yaw)
        main = next(i for i, p in zip(geom_ids, item.shape.parts) if p.collide)
        entities.append(
            Entity(
                name=name,
                role=item.role,
                category=item.category,
                colour=item.colour,
                rgba=tuple(float(v) for v in model.geom_rgba[main]),
                body_name=name,
                body_id=body_id,
                geom_names=tuple(geom_names),
                geom_ids=geom_ids,
                position=pos,
                quat=quat,
                yaw=yaw,
                half_extents=item.shape.half_extents,
                footprint=footprint,
                surface=item.surface,
                support=item.support,
                mass=float(model.body_subtreemass[body_id]) if item.role in ("object", "anchor") else 0.0,
            )
        )
    return SceneInfo(
        cfg.name,
        GENERATOR_VERSION,
        int(base_seed),
        int(index),
        layout.room,
        tuple(entities),
        tuple(int(v) for v in geom_entity),
    )


def generate(cfg: FamilyConfig, base_seed: int, index: int, settle_steps: int | None = None) -> Scene:
    """Build, compile and settle one scene of family ``cfg``."""
    import mujoco

    rng = np.random.default_rng([int(base_seed), int(index)])
    layout = plan_layout(cfg, rng)
    spec, parts_of = build_spec(layout, f"{cfg.name}_v{GENERATOR_VERSION}_{base_seed}_{index}")
    model = spec.compile()
    data = mujoco.MjData(model)
    randomize_state(model, data, rng, cfg.settle_steps if settle_steps is None else settle_steps)
    info = snapshot_info(cfg, base_seed, index, layout, parts_of, model, data)
    return Scene(spec=spec, model=model, data=data, info=info)

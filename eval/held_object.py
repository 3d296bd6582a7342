"""The object the robot holds in a place episode, made real: a free body added to the scene.

Episode generation (``data_gen.approach``) gives a place episode a held object of a category and
colour that are not in the scene, and keeps only its words, bounding radius and half height; the
body itself never exists, since rendering the views does not need it. Executing the place does: the
released object must fall and rest under MuJoCo physics. So this module

1. replays the episode generator's draw of that object (``data_gen.approach.draw_held_object`` on the
   same ``np.random.Generator`` stream) to get its exact ``Shape``, and checks that the replay gives the words, radius and half
   height the episode recorded, raising if ``data_gen`` changed how it draws (never a guessed shape);
2. adds it to a copy of the scene's ``MjSpec`` as a free body with the scene builder's parts,
   density and friction, parked outside the room, re-compiles, and copies the settled state of every
   other body (the new body's joint comes last, so the old ``qpos`` addresses do not move);
3. returns a ``Scene`` whose ``SceneInfo`` also lists the held object, so ``simulate_place`` and
   segmentation lookups see it like any other object.

Deterministic: everything follows from ``(base_seed, scene index)`` and the episode's target.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

HELD_PREFIX = "held_"


def parking_position(info, height: float = 0.5) -> tuple[float, float, float]:
    """A point 3 m outside the room's north-east corner (m, world), out of every robot view."""
    return (info.room.x_max + 3.0, info.room.y_max + 3.0, height)


def replay_held_object(info, rng: np.random.Generator, receptacle: str):
    """``(kind, colour, shape)`` the place episode targeting ``receptacle`` holds.

    ``rng`` must be the episode's generator *before* ``plan_approach`` consumed it: the generator
    draws one held object per receptacle, in ``info.receptacles`` order, first thing
    (``approach._place_targets``), each with ``approach.draw_held_object``, which this replays.
    """
    from unilm_nav.data_gen.approach import draw_held_object

    for entity in info.receptacles:
        drawn = draw_held_object(info, rng)
        if entity.name == receptacle:
            return drawn
    raise KeyError(
        f"replay_held_object: {receptacle!r} is not a receptacle of scene {info.family}/{info.index}"
    )


def check_replay(target, kind, colour, shape) -> None:
    """Raise if the replayed object is not the one the episode recorded (``approach.Target``)."""
    from unilm_nav.data_gen.approach import object_words

    words = object_words(colour, kind.category)
    if (
        words != target.object_words
        or not math.isclose(shape.radius_xy, target.held_radius, abs_tol=1e-9)
        or not math.isclose(shape.half_extents[2], target.object_half_height, abs_tol=1e-9)
    ):
        raise RuntimeError(
            f"eval.held_object: replaying the held object gave {words!r} (radius {shape.radius_xy:.4f} m, half height "
            f"{shape.half_extents[2]:.4f} m) but the episode holds {target.object_words!r} (radius "
            f"{target.held_radius:.4f} m, half height {target.object_half_height:.4f} m): data_gen.approach."
            "_place_targets changed how it draws the held objects; update replay_held_object to match"
        )


def add_free_object(scene, name: str, kind, colour: str, shape, position=None):
    """A new ``Scene``: ``scene`` plus a free body ``name`` of ``shape`` at ``position`` (default parked)."""
    import mujoco
    from unilm_nav.data_gen.scenes.builder import GROUP_MOVABLE, add_parts
    from unilm_nav.data_gen.scenes.types import Entity, Rect2D, Scene

    info = scene.info
    position = parking_position(info, shape.half_extents[2]) if position is None else tuple(position)
    spec = scene.spec.copy()
    body = spec.worldbody.add_body(name=name, pos=list(position), quat=[1.0, 0.0, 0.0, 0.0])
    body.add_freejoint(name=f"{name}/free")
    geom_names = add_parts(body, name, shape.parts, GROUP_MOVABLE, kind.density, kind.rolls)
    model = spec.compile()
    data = mujoco.MjData(model)
    old = scene.model
    if model.nq != old.nq + 7 or model.nv != old.nv + 6:
        raise RuntimeError(
            f"eval.held_object: adding {name} changed qpos {old.nq} -> {model.nq}; expected +7"
        )
    data.qpos[: old.nq] = scene.data.qpos
    body_id = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name))
    qadr = int(model.jnt_qposadr[model.body_jntadr[body_id]])
    data.qpos[qadr : qadr + 3] = position
    data.qpos[qadr + 3 : qadr + 7] = [1.0, 0.0, 0.0, 0.0]
    mujoco.mj_forward(model, data)
    geom_ids = tuple(int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g)) for g in geom_names)
    main = next(i for i, p in zip(geom_ids, shape.parts) if p.collide)
    entity = Entity(
        name=name,
        role="object",
        category=kind.category,
        colour=colour,
        rgba=tuple(float(v) for v in model.geom_rgba[main]),
        body_name=name,
        body_id=body_id,
        geom_names=tuple(geom_names),
        geom_ids=geom_ids,
        position=tuple(float(v) for v in position),
        quat=(1.0, 0.0, 0.0, 0.0),
        yaw=0.0,
        half_extents=tuple(float(v) for v in shape.half_extents),
        footprint=Rect2D((float(position[0]), float(position[1])), tuple(shape.half_extents[:2]), 0.0),
        support=None,
        mass=float(model.body_subtreemass[body_id]),
    )
    geom_entity = list(info.geom_entity) + [-1] * (model.ngeom - len(info.geom_entity))
    for g in geom_ids:
        geom_entity[g] = len(info.entities)
    new_info = dataclasses.replace(info, entities=info.entities + (entity,), geom_entity=tuple(geom_entity))
    return Scene(spec=spec, model=model, data=data, info=new_info)


def with_held_object(scene, target, seed: int, scene_index: int):
    """``(scene with the held object parked, its entity name)`` for a place episode's ``target``."""
    from unilm_nav.data_gen.scene_job import episode_rng

    kind, colour, shape = replay_held_object(
        scene.info, episode_rng(seed, scene_index, "place"), target.receptacle
    )
    check_replay(target, kind, colour, shape)
    name = f"{HELD_PREFIX}{colour}_{kind.category}"
    return add_free_object(scene, name, kind, colour, shape), name


def park_entity(scene, name: str):
    """A new ``Scene`` sharing the model, with entity ``name`` (a free body) parked outside the room
    and no longer standing on anything: the object the robot picked up and now carries."""
    import mujoco
    from unilm_nav.data_gen.scenes.types import Scene

    info, model = scene.info, scene.model
    entity = info.entity(name)
    data = mujoco.MjData(model)
    data.qpos[:] = scene.data.qpos
    qadr = int(model.jnt_qposadr[model.body_jntadr[entity.body_id]])
    position = parking_position(info, entity.half_extents[2])
    data.qpos[qadr : qadr + 3] = position
    data.qpos[qadr + 3 : qadr + 7] = [math.cos(entity.yaw / 2), 0.0, 0.0, math.sin(entity.yaw / 2)]
    mujoco.mj_forward(model, data)
    moved = dataclasses.replace(
        entity, position=tuple(float(v) for v in position), support=None, footprint=None
    )
    entities = tuple(moved if e.name == name else e for e in info.entities)
    return Scene(spec=scene.spec, model=model, data=data, info=dataclasses.replace(info, entities=entities))

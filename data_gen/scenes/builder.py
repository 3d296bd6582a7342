"""Turn a ``Layout`` into a MuJoCo scene: an ``MjSpec`` (structure), its compiled model, a settled state
(dm_control's second hook, ``randomize_state``) and the ``SceneInfo`` snapshot.

Geom groups, so renderers and labellers can show or hide classes of things with ``MjvOption``:
0 = room structure (floor, walls), 1 = static furniture (receptacles, obstacles), 2 = movable things
(objects, anchors), 3 = the ceiling (MuJoCo hides group 3 by default, so overview cameras above the
room see in; robot views switch it on). Every geom is named ``<entity>/<part>``; segmentation maps
geom id -> entity through ``SceneInfo.geom_entity``.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

from .parts import PALETTE, Part, rgba
from .placement import Layout
from .types import Rect2D, RoomInfo

GROUP_STRUCTURE, GROUP_FURNITURE, GROUP_MOVABLE, GROUP_CEILING = 0, 1, 2, 3
_GEOM_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
}
_FRICTION = (1.0, 0.01, 0.001)  # sliding, torsional, rolling
_ROLLING_FRICTION = (1.0, 0.02, 0.01)  # fruit and other round things must not roll away


def _yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def add_parts(
    body, owner: str, parts: tuple[Part, ...], group: int, density: float, rolls: bool
) -> list[str]:
    """Add ``parts`` as geoms of ``body`` (names ``owner/part``); returns the geom names. Public because
    the benchmark adds the held object to a built scene with exactly these geoms (``eval.held_object``)."""
    names = []
    for part in parts:
        name = f"{owner}/{part.name}"
        size = list(part.size) + [0.0] * (3 - len(part.size))
        geom = body.add_geom(
            name=name,
            type=_GEOM_TYPES[part.kind],
            size=size,
            pos=list(part.pos),
            quat=list(part.quat),
            rgba=list(part.rgba),
            group=group,
        )
        if not part.collide:
            geom.contype, geom.conaffinity, geom.density = 0, 0, 0.0
        elif density > 0:
            geom.density = part.density if part.density is not None else density
            geom.friction = list(_ROLLING_FRICTION if rolls else _FRICTION)
            geom.condim = 6 if rolls else 4
        names.append(name)
    return names


def _add_room(spec: mujoco.MjSpec, room: RoomInfo) -> dict[str, tuple[list[str], Rect2D | None]]:
    """Floor, four walls with skirting, ceiling and lights; returns structure entity -> (geoms, footprint)."""
    width, depth = room.size
    t, h = room.wall_thickness, room.wall_height
    floor_rgb = np.asarray(PALETTE[room.floor_colour])
    spec.add_texture(
        name="floor_tiles",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        width=512,
        height=512,
        rgb1=list(floor_rgb),
        rgb2=list(floor_rgb * 0.82),
        mark=mujoco.mjtMark.mjMARK_EDGE,
        markrgb=list(floor_rgb * 0.6),
    )
    floor_mat = spec.add_material(
        name="floor", texrepeat=[1.0, 1.0], texuniform=True, specular=0.1, shininess=0.1
    )
    floor_mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_tiles"
    spec.add_material(name="wall", rgba=list(rgba(room.wall_colour)), specular=0.05, shininess=0.05)
    world = spec.worldbody
    structure: dict[str, tuple[list[str], Rect2D | None]] = {}
    world.add_geom(
        name="floor/plane",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[width / 2 + t, depth / 2 + t, 0.1],
        material="floor",
        group=GROUP_STRUCTURE,
    )
    structure["floor"] = (["floor/plane"], None)
    walls = {  # name: (centre xy, half sizes along x and y)
        "wall_north": ((0.0, room.y_max + t / 2), (width / 2 + t, t / 2)),
        "wall_south": ((0.0, room.y_min - t / 2), (width / 2 + t, t / 2)),
        "wall_east": ((room.x_max + t / 2, 0.0), (t / 2, depth / 2 + t)),
        "wall_west": ((room.x_min - t / 2, 0.0), (t / 2, depth / 2 + t)),
    }
    for name, ((x, y), (hx, hy)) in walls.items():
        world.add_geom(
            name=f"{name}/panel",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[hx, hy, h / 2],
            pos=[x, y, h / 2],
            material="wall",
            group=GROUP_STRUCTURE,
        )
        inward = np.array([-np.sign(x), -np.sign(y)]) * (t / 2 + 0.006)
        world.add_geom(
            name=f"{name}/skirting",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[x + inward[0], y + inward[1], 0.04],
            size=[hx if hx > t else 0.006, hy if hy > t else 0.006, 0.04],
            rgba=list(rgba("white", 0.9)),
            contype=0,
            conaffinity=0,
            group=GROUP_STRUCTURE,
        )
        structure[name] = ([f"{name}/panel", f"{name}/skirting"], Rect2D((x, y), (hx, hy), 0.0))
    world.add_geom(
        name="ceiling/panel",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[width / 2 + t, depth / 2 + t, 0.02],
        pos=[0, 0, h + 0.02],
        rgba=list(rgba("white")),
        contype=0,
        conaffinity=0,
        group=GROUP_CEILING,
    )
    structure["ceiling"] = (["ceiling/panel"], None)
    world.add_light(
        name="sun",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0, 0, h + 2],
        dir=[0.3, 0.2, -1.0],
        diffuse=[0.55, 0.55, 0.52],
        specular=[0.1, 0.1, 0.1],
        castshadow=True,
    )
    world.add_light(
        name="room_light",
        type=mujoco.mjtLightType.mjLIGHT_POINT,
        pos=[0, 0, h - 0.3],
        diffuse=[0.3, 0.3, 0.28],
        specular=[0.0, 0.0, 0.0],
        castshadow=False,
    )
    return structure


def build_spec(
    layout: Layout, model_name: str
) -> tuple[mujoco.MjSpec, dict[str, tuple[list[str], Rect2D | None]]]:
    """The structure hook's output as an ``MjSpec``; nothing is compiled yet."""
    spec = mujoco.MjSpec()
    spec.modelname = model_name
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    spec.visual.headlight.specular = [0.05, 0.05, 0.05]
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 1280
    spec.visual.map.znear = 0.002  # x extent: ~2 cm near plane for close wrist views
    spec.stat.extent = float(np.hypot(*layout.room.size))
    spec.stat.center = [0.0, 0.0, 1.0]
    parts_of = _add_room(spec, layout.room)
    for item in layout.placements:
        body = spec.worldbody.add_body(name=item.name, pos=list(item.position), quat=_yaw_quat(item.yaw))
        if item.role in ("object", "anchor"):
            body.add_freejoint(name=f"{item.name}/free")
            names = add_parts(body, item.name, item.shape.parts, GROUP_MOVABLE, item.density, item.rolls)
        else:
            names = add_parts(body, item.name, item.shape.parts, GROUP_FURNITURE, 0.0, False)
        parts_of[item.name] = (names, item.footprint)
    return spec, parts_of


def randomize_state(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    rng: np.random.Generator,
    settle_steps: int,
    yaw_jitter: float = 0.15,
    xy_jitter: float = 0.002,
) -> None:
    """State hook: reset, jitter every free body's yaw (rad) and xy (m) a little, then let physics
    settle for ``settle_steps`` and zero the velocities. The jitter stays inside the layout's margins."""
    mujoco.mj_resetData(model, data)
    for joint in range(model.njnt):
        if model.jnt_type[joint] != mujoco.mjtJoint.mjJNT_FREE:
            continue
        adr = model.jnt_qposadr[joint]
        data.qpos[adr : adr + 2] += rng.uniform(-xy_jitter, xy_jitter, size=2)
        turn = np.array(_yaw_quat(rng.uniform(-yaw_jitter, yaw_jitter)))
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, turn, data.qpos[adr + 3 : adr + 7])
        data.qpos[adr + 3 : adr + 7] = quat
    mujoco.mj_forward(model, data)
    for _ in range(settle_steps):
        mujoco.mj_step(model, data)
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)

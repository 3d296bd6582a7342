"""Structure randomisation: where everything goes, decided before a spec exists (dm_control's
"initialize_episode_mjcf" hook), as pure numpy on a ``np.random.Generator``.

The room is centred on the world origin. Receptacles go against walls (back to the wall) or stand
free; obstacles stand around receptacles facing them, plus a few near walls; floor clutter lies
anywhere free; objects and anchors stand on receptacle tops. Non-overlap is checked with oriented
floor rectangles for floor things and with bounding circles on surfaces (circles make any later
yaw jitter safe). A square of half-size ``FamilyConfig.spawn_clearance`` at the room centre stays free.
"""

from __future__ import annotations

import numpy as np

from .catalog import OBSTACLES, RECEPTACLES, floor_clutter_for
from .families import FamilyConfig
from .parts import Shape
from .placement import Layout, Namer, Placement, movable, rot2
from .tabletop import place_on_surfaces
from .types import FLOOR, Rect2D, RoomInfo, Surface

Rng = np.random.Generator
# Wall index -> yaw that turns a receptacle's back (+y) to that wall: north (+y), south, east (+x), west.
_WALL_YAW = (0.0, np.pi, -np.pi / 2, np.pi / 2)


def _inside(room: RoomInfo, rect: Rect2D, margin: float) -> bool:
    c = rect.corners()
    return bool(
        (c[:, 0] >= room.x_min + margin).all()
        and (c[:, 0] <= room.x_max - margin).all()
        and (c[:, 1] >= room.y_min + margin).all()
        and (c[:, 1] <= room.y_max - margin).all()
    )


def _free(rect: Rect2D, blocked: list[Rect2D], clearance: float) -> bool:
    return not any(rect.overlaps(other, clearance) for other in blocked)


def sample_room(cfg: FamilyConfig, rng: Rng) -> RoomInfo:
    width, depth = rng.uniform(*cfg.room_size, size=2)
    return RoomInfo(
        x_min=-width / 2,
        x_max=width / 2,
        y_min=-depth / 2,
        y_max=depth / 2,
        wall_height=float(rng.uniform(*cfg.wall_height)),
        wall_thickness=0.1,
        floor_colour=str(rng.choice(cfg.floor_colours)),
        wall_colour=str(rng.choice(cfg.wall_colours)),
    )


def _receptacle_rect(rng: Rng, room: RoomInfo, half: tuple[float, float], against_wall: bool) -> Rect2D:
    hx, hy = half
    if against_wall:
        wall = int(rng.integers(4))
        gap = rng.uniform(0.01, 0.04)
        if wall < 2:
            s = rng.uniform(room.x_min + hx + 0.05, max(room.x_min + hx + 0.05, room.x_max - hx - 0.05))
            y = room.y_max - gap - hy if wall == 0 else room.y_min + gap + hy
            return Rect2D((float(s), float(y)), half, _WALL_YAW[wall])
        s = rng.uniform(room.y_min + hx + 0.05, max(room.y_min + hx + 0.05, room.y_max - hx - 0.05))
        x = room.x_max - gap - hy if wall == 2 else room.x_min + gap + hy
        return Rect2D((float(x), float(s)), half, _WALL_YAW[wall])
    yaw = float(rng.choice([0.0, np.pi / 2]) + rng.uniform(-0.25, 0.25))
    reach = 0.4 + max(hx, hy)
    x = rng.uniform(room.x_min + reach, max(room.x_min + reach, room.x_max - reach))
    y = rng.uniform(room.y_min + reach, max(room.y_min + reach, room.y_max - reach))
    return Rect2D((float(x), float(y)), half, yaw)


def place_receptacles(
    cfg: FamilyConfig, rng: Rng, room: RoomInfo, spawn: Rect2D, namer: Namer
) -> list[Placement]:
    categories = [c for c, _ in cfg.receptacles]
    weights = np.array([w for _, w in cfg.receptacles], dtype=float)
    target = int(rng.integers(cfg.n_receptacles[0], cfg.n_receptacles[1] + 1))
    placed: list[Placement] = []
    for _ in range(12 * target + 40):
        if len(placed) >= target:
            break
        kind = RECEPTACLES[str(rng.choice(categories, p=weights / weights.sum()))]
        if kind.category in ("bed", "sofa") and any(p.category == kind.category for p in placed):
            continue
        colour = str(rng.choice(kind.colours))
        furn = kind.build(rng, colour)
        half = (furn.shape.half_extents[0], furn.shape.half_extents[1])
        for _ in range(30):
            rect = _receptacle_rect(rng, room, half, furn.against_wall)
            margin = 0.005 if furn.against_wall else 0.4
            if (
                _inside(room, rect, margin)
                and not rect.overlaps(spawn)
                and _free(rect, [p.footprint for p in placed], cfg.receptacle_clearance)
            ):
                break
        else:
            continue
        centre = np.asarray(rect.centre) + rot2(rect.yaw) @ np.asarray(furn.surface.centre)
        surface = Surface(
            Rect2D((float(centre[0]), float(centre[1])), furn.surface.half_size, rect.yaw),
            furn.surface_height,
        )
        placed.append(
            Placement(
                namer(kind.category),
                "receptacle",
                kind.category,
                colour,
                furn.shape,
                (rect.centre[0], rect.centre[1], 0.0),
                rect.yaw,
                rect,
                surface=surface,
                against_wall=furn.against_wall,
            )
        )
    if not placed:
        raise RuntimeError(f"layout: no receptacle fits a {room.size[0]:.2f} x {room.size[1]:.2f} m room")
    return placed


def place_obstacles(
    cfg: FamilyConfig, rng: Rng, room: RoomInfo, spawn: Rect2D, receptacles: list[Placement], namer: Namer
) -> list[Placement]:
    """Obstacles that face receptacles (chairs at tables, stools at counters), then a few near walls."""
    blocked = [p.footprint for p in receptacles]
    placed: list[Placement] = []

    def add(category: str, rect_for) -> None:
        kind = OBSTACLES[category]
        colour = str(rng.choice(kind.colours))
        shape = kind.build(rng, colour)
        for _ in range(25):
            rect = rect_for(shape)
            if _inside(room, rect, 0.02) and not rect.overlaps(spawn) and _free(rect, blocked, 0.04):
                blocked.append(rect)
                placed.append(
                    Placement(
                        namer(category),
                        "obstacle",
                        category,
                        colour,
                        shape,
                        (rect.centre[0], rect.centre[1], 0.0),
                        rect.yaw,
                        rect,
                    )
                )
                return

    for rec in receptacles:
        sides = [(1, 0), (-1, 0), (0, -1)] + ([] if rec.against_wall else [(0, 1)])
        hx, hy = rec.footprint.half_size

        def facing(shape: Shape, rec=rec, sides=sides, hx=hx, hy=hy) -> Rect2D:
            nx, ny = sides[int(rng.integers(len(sides)))]
            ox, oy = shape.half_extents[0], shape.half_extents[1]
            gap = rng.uniform(0.05, 0.35) + oy
            along = (hx if ny else hy) - ox
            t = rng.uniform(-max(along, 0.0), max(along, 0.0))
            local = np.array([nx * (hx + gap) + ny * t, ny * (hy + gap) + nx * t])
            centre = np.asarray(rec.footprint.centre) + rot2(rec.yaw) @ local
            normal = rot2(rec.yaw) @ np.array([nx, ny], dtype=float)
            yaw = float(np.arctan2(normal[1], normal[0]) - np.pi / 2 + rng.uniform(-0.25, 0.25))
            return Rect2D((float(centre[0]), float(centre[1])), (ox, oy), yaw)

        for category, most in RECEPTACLES[rec.category].neighbours:
            for _ in range(int(rng.integers(0, most + 1))):
                add(category, facing)

    def near_wall(shape: Shape) -> Rect2D:
        ox, oy = shape.half_extents[0], shape.half_extents[1]
        reach = max(ox, oy) + rng.uniform(0.03, 0.4)
        wall = int(rng.integers(4))
        if wall < 2:
            x = rng.uniform(room.x_min + reach, room.x_max - reach)
            y = room.y_max - reach if wall == 0 else room.y_min + reach
        else:
            y = rng.uniform(room.y_min + reach, room.y_max - reach)
            x = room.x_max - reach if wall == 2 else room.x_min + reach
        return Rect2D((float(x), float(y)), (ox, oy), float(rng.uniform(-np.pi, np.pi)))

    for _ in range(int(rng.integers(cfg.free_obstacles[0], cfg.free_obstacles[1] + 1))):
        add(str(rng.choice(["bin", "plant", "pouf", "stool"])), near_wall)
    return placed


def place_floor_clutter(
    cfg: FamilyConfig, rng: Rng, room: RoomInfo, spawn: Rect2D, blocked: list[Rect2D], namer: Namer
) -> list[Placement]:
    kinds = floor_clutter_for(cfg.rooms)
    placed: list[Placement] = []
    for _ in range(int(rng.integers(cfg.floor_clutter[0], cfg.floor_clutter[1] + 1))):
        kind = kinds[int(rng.integers(len(kinds)))]
        colour = str(rng.choice(kind.colours))
        shape = kind.build(rng, colour)
        for _ in range(25):
            r = shape.radius_xy + 0.05
            xy = (rng.uniform(room.x_min + r, room.x_max - r), rng.uniform(room.y_min + r, room.y_max - r))
            yaw = float(rng.uniform(-np.pi, np.pi))
            rect = Rect2D((float(xy[0]), float(xy[1])), shape.half_extents[:2], yaw)
            if not rect.overlaps(spawn) and _free(rect, blocked, 0.1):
                item = movable(
                    namer(f"{colour}_{kind.category}"), "object", kind, colour, shape, xy, 0.0, yaw, FLOOR
                )
                blocked.append(rect)
                placed.append(item)
                break
    return placed


def plan_layout(cfg: FamilyConfig, rng: Rng) -> Layout:
    """Sample a whole room: receptacles, obstacles, floor clutter, then things on surfaces."""
    room = sample_room(cfg, rng)
    namer = Namer()
    c = cfg.spawn_clearance
    spawn = Rect2D(room.centre, (c, c), 0.0)
    receptacles = place_receptacles(cfg, rng, room, spawn, namer)
    obstacles = place_obstacles(cfg, rng, room, spawn, receptacles, namer)
    blocked = [p.footprint for p in receptacles + obstacles]
    clutter = place_floor_clutter(cfg, rng, room, spawn, blocked, namer)
    on_top = place_on_surfaces(cfg, rng, receptacles, namer)
    return Layout(room, tuple(receptacles + obstacles + clutter + on_top))

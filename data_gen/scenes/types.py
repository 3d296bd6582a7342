"""Frozen metadata of a generated scene: what labellers, planners and evaluators read, without rendering.

Everything is in the world frame (metres, z up, yaw in radians counter-clockwise from world x) and is
a snapshot taken after the scene settled. ``SceneInfo`` is a pure value: it imports no MuJoCo, so
labellers that only need geometry (occupancy, surfaces, names) stay cheap to import and test.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover - typing only
    import mujoco

# Roles an entity can play. "object" = graspable item (on a surface or the floor); "anchor" = a
# landmark on a surface used for spatial relations (monitor, lamp, plate, ...); "obstacle" = static
# floor furniture that blocks approaches (chairs, stools, bins); "structure" = floor, walls, ceiling.
ROLES = ("structure", "receptacle", "obstacle", "anchor", "object")
FLOOR = "floor"


def _rotation_2d(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class Rect2D:
    """An oriented rectangle on the floor plane: centre (x, y) m, half sizes (hx, hy) m along its own
    axes, and yaw (rad) of its x axis from world x."""

    centre: tuple[float, float]
    half_size: tuple[float, float]
    yaw: float

    def corners(self) -> np.ndarray:
        """4x2 world xy corners, counter-clockwise."""
        hx, hy = self.half_size
        local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        return local @ _rotation_2d(self.yaw).T + np.asarray(self.centre)

    def to_local(self, points_xy: np.ndarray) -> np.ndarray:
        """World xy points (N x 2) expressed in the rectangle's own axes."""
        return (np.asarray(points_xy, dtype=float).reshape(-1, 2) - np.asarray(self.centre)) @ _rotation_2d(
            self.yaw
        )

    def contains(self, points_xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Boolean per point: inside the rectangle shrunk by ``margin`` m (negative margin grows it)."""
        local = np.abs(self.to_local(points_xy))
        return (local[:, 0] <= self.half_size[0] - margin) & (local[:, 1] <= self.half_size[1] - margin)

    def grown(self, by: float) -> Rect2D:
        """The same rectangle with every side moved outwards by ``by`` m."""
        return Rect2D(self.centre, (self.half_size[0] + by, self.half_size[1] + by), self.yaw)

    def overlaps(self, other: Rect2D, clearance: float = 0.0) -> bool:
        """Separating-axis test; True if the rectangles come closer than ``clearance`` m (approximately:
        both are grown by half the clearance, so corners count as a box, not a rounded one)."""
        a, b = self.grown(clearance / 2), other.grown(clearance / 2)
        ca, cb = a.corners(), b.corners()
        for yaw in (a.yaw, b.yaw):
            for axis in (np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])):
                pa, pb = ca @ axis, cb @ axis
                if pa.max() < pb.min() or pb.max() < pa.min():
                    return False
        return True


@dataclass(frozen=True)
class Surface:
    """A flat, horizontal top surface where things can be placed: a rectangle at ``height`` m above the
    floor (world z of the top face)."""

    rect: Rect2D
    height: float

    @property
    def centre(self) -> tuple[float, float, float]:
        return (self.rect.centre[0], self.rect.centre[1], self.height)

    @property
    def half_size(self) -> tuple[float, float]:
        return self.rect.half_size

    @property
    def yaw(self) -> float:
        return self.rect.yaw


@dataclass(frozen=True)
class Entity:
    """One named thing in the scene and where its MuJoCo parts are.

    ``position``/``quat`` (w, x, y, z) are the body frame in world after settling; for objects and
    anchors the body frame sits at the centre of their bounding box, ``half_extents`` (m, body frame).
    For receptacles and obstacles the body frame is on the floor under the footprint centre.
    ``footprint`` is the floor rectangle the entity covers; ``surface`` is set for receptacles;
    ``support`` names the receptacle an object or anchor stands on ("floor" for floor items).
    ``mass`` (kg) is set for movable things only; static furniture and structure report 0.
    """

    name: str
    role: str
    category: str
    colour: str
    rgba: tuple[float, float, float, float]
    body_name: str
    body_id: int
    geom_names: tuple[str, ...]
    geom_ids: tuple[int, ...]
    position: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    yaw: float
    half_extents: tuple[float, float, float]
    footprint: Rect2D | None = None
    surface: Surface | None = None
    support: str | None = None
    mass: float = 0.0

    @property
    def display_name(self) -> str:
        """Words a prompt can use, e.g. "red mug"; receptacles and structure drop the colour."""
        words = self.category.replace("_", " ")
        if self.role in ("object", "anchor") and self.colour:
            return f"{self.colour} {words}"
        return words

    @property
    def movable(self) -> bool:
        return self.role in ("object", "anchor")


@dataclass(frozen=True)
class RoomInfo:
    """The room's inner wall faces (m, world) and its look."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    wall_height: float
    wall_thickness: float
    floor_colour: str
    wall_colour: str

    @property
    def size(self) -> tuple[float, float]:
        return (self.x_max - self.x_min, self.y_max - self.y_min)

    @property
    def centre(self) -> tuple[float, float]:
        return (0.5 * (self.x_min + self.x_max), 0.5 * (self.y_min + self.y_max))


@dataclass(frozen=True)
class SceneInfo:
    """All metadata of one generated scene, reproducible from ``(family, generator_version, base_seed,
    index)``. ``geom_entity[g]`` is the index into ``entities`` of the entity owning geom id ``g``
    (-1 for none), so a segmentation image of geom ids maps to entities in one lookup."""

    family: str
    generator_version: int
    base_seed: int
    index: int
    room: RoomInfo
    entities: tuple[Entity, ...]
    geom_entity: tuple[int, ...]

    def entity(self, name: str) -> Entity:
        for entity in self.entities:
            if entity.name == name:
                return entity
        names = [e.name for e in self.entities]
        close = difflib.get_close_matches(name, names, n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise KeyError(f"SceneInfo has no entity {name!r}{hint} (valid: {', '.join(names)})")

    def entity_index(self, name: str) -> int:
        return self.entities.index(self.entity(name))

    def with_role(self, role: str) -> tuple[Entity, ...]:
        if role not in ROLES:
            raise ValueError(f"role must be one of {ROLES}, got {role!r}")
        return tuple(e for e in self.entities if e.role == role)

    @property
    def objects(self) -> tuple[Entity, ...]:
        return self.with_role("object")

    @property
    def receptacles(self) -> tuple[Entity, ...]:
        return self.with_role("receptacle")

    @property
    def obstacles(self) -> tuple[Entity, ...]:
        return self.with_role("obstacle")

    @property
    def anchors(self) -> tuple[Entity, ...]:
        return self.with_role("anchor")

    def on(self, receptacle: str) -> tuple[Entity, ...]:
        """Objects and anchors standing on the named receptacle (or "floor")."""
        return tuple(e for e in self.entities if e.support == receptacle)

    def entity_of_geom(self, geom_id: int) -> Entity | None:
        if 0 <= geom_id < len(self.geom_entity) and self.geom_entity[geom_id] >= 0:
            return self.entities[self.geom_entity[geom_id]]
        return None

    def entity_index_image(self, geom_ids: np.ndarray) -> np.ndarray:
        """Map an image of geom ids (-1 = background) to entity indices (-1 = none), int32."""
        table = np.asarray(self.geom_entity + (-1,), dtype=np.int32)  # index -1 hits the trailing -1
        ids = np.asarray(geom_ids)
        ids = np.where((ids >= 0) & (ids < len(self.geom_entity)), ids, -1)
        return table[ids]

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly nested dict (tuples become lists)."""
        import dataclasses

        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Scene:
    """A built scene: the spec it was compiled from, the compiled model, its settled state and metadata.

    The references are frozen, the MuJoCo objects they point to are not: stepping ``data`` moves the
    objects, while ``info`` stays the post-settle snapshot.
    """

    spec: mujoco.MjSpec
    model: mujoco.MjModel
    data: mujoco.MjData
    info: SceneInfo

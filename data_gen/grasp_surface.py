"""Whether a grasp point lies on the object: the one rule the labeller and the scorer share.

A snap grasp closes the gripper at the grasp point, so the point must be on the object's surface or
inside it: a point 3 cm above a cup closes the fingers on air. The tolerance
(``GRASP_SURFACE_TOLERANCE``, 1 cm) is what the point may lie *outside* the object's colliding geoms:

- it must cover the lifting error of a point on the object: the pipeline's lifted point is within
  0.31 cm of the true surface point (an independent check over borders, 16-bit depth and holes), and
  the median depth window on a curved or tilted object adds a few millimetres more;
- it must stay small against the gripper: the fingers close on the grasp centre, so a centre outside
  the object by more than the fingertips' half-thickness closes them beside it. Stretch's fingertip
  pads are a couple of centimetres across, so 1 cm keeps the pads on the object; the old 3 cm let a
  point 2.9 cm above an object pass.

The labeller keeps only pick points within the tolerance, so the oracle meets it by construction.
Distances are to primitive geoms at their poses in ``data`` (exact for boxes, spheres, cylinders and
capsules; ellipsoids by a scaled-sphere approximation, exact on their axes).
"""

from __future__ import annotations

import numpy as np

GRASP_SURFACE_TOLERANCE = 0.01  # m outside the object's geoms (module docstring)


def distance_to_geom(model, data, geom: int, point: np.ndarray) -> float:
    """Distance (m) from a world point to one primitive geom's surface, 0 on or inside it."""
    import mujoco

    p = data.geom_xmat[geom].reshape(3, 3).T @ (np.asarray(point, dtype=np.float64) - data.geom_xpos[geom])
    size, kind = model.geom_size[geom], int(model.geom_type[geom])
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return float(np.linalg.norm(np.maximum(np.abs(p) - size, 0.0)))
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return max(float(np.linalg.norm(p)) - size[0], 0.0)
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return float(np.hypot(max(np.hypot(p[0], p[1]) - size[0], 0.0), max(abs(p[2]) - size[1], 0.0)))
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return max(float(np.hypot(np.hypot(p[0], p[1]), max(abs(p[2]) - size[1], 0.0))) - size[0], 0.0)
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        scaled = float(np.linalg.norm(p / size))
        return max(scaled - 1.0, 0.0) * float(size.min())
    return float(np.linalg.norm(p))  # other types do not occur in generated scenes


def distance_to_entity(scene, entity_name: str, point_world) -> float:
    """How far (m) ``point_world`` lies from the entity's colliding geoms (0 on or inside one), at
    their poses in ``scene.data``."""
    model, data = scene.model, scene.data
    point = np.asarray(point_world, dtype=np.float64)
    geoms = [
        g
        for g in scene.info.entity(entity_name).geom_ids
        if model.geom_contype[g] or model.geom_conaffinity[g]
    ]
    return min(distance_to_geom(model, data, g, point) for g in geoms)


def grasp_on_object(scene, entity_name: str, point_world) -> tuple[bool, float]:
    """``(on, distance)``: whether a snap grasp at ``point_world`` holds ``entity_name`` (within
    ``GRASP_SURFACE_TOLERANCE`` of its geoms), and the distance (m) it lies outside them."""
    off = distance_to_entity(scene, entity_name, point_world)
    return off <= GRASP_SURFACE_TOLERANCE, off

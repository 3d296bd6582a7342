"""Scene helpers the manipulation tests share: an object standing on a receptacle, and a Stretch base
pose beside a target (plain functions, imported by the test modules of this folder)."""

from __future__ import annotations

import math

import numpy as np
import pytest


def object_on_receptacle(scene):
    for obj in scene.info.objects:
        if obj.support and obj.support != "floor":
            return obj, scene.info.entity(obj.support)
    pytest.skip("scene has no object on a receptacle")


def stretch_pose_facing(target_xyz, away_from_xy, reach):
    """Stretch's arm extends along base -y from a shoulder at (0, -0.15): stand beside the target."""
    d = np.asarray(target_xyz[:2]) - np.asarray(away_from_xy)
    d /= np.linalg.norm(d)
    base = np.asarray(target_xyz[:2]) + d * (0.15 + reach)
    return float(base[0]), float(base[1]), math.atan2(-d[0], d[1])

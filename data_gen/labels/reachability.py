"""Quick, vectorised reachability of many target points: for choosing among candidate place pixels
before the exact check (``base_pose.feasible_base_poses``) of the chosen one.

A candidate base pose is one of ``base_pose``'s rings and bearings. Instead of testing the footprint
cell by cell, it is covered by a few discs (``footprint_discs``) and each disc's centre is looked up
in the clearance map: surely collision-free if every disc fits. Conservative (a pose it rejects may
be feasible), never optimistic, and 2-4 lookups per pose instead of hundreds.
"""

from __future__ import annotations

import math

import numpy as np
from unilm_nav.engine.geometry import heading_to_face

from .base_pose import BasePoseConfig, ring_reachable


def footprint_discs(robot, margin: float) -> tuple[np.ndarray, float]:
    """Discs covering the footprint grown by ``margin``: centres (n x 2, base frame, along the longer
    side) and their common radius (m). A footprint is surely free if every disc's clearance is at
    least that radius (a conservative, 2-4 lookup stand-in for the cell-by-cell check)."""
    length, width = robot.footprint_length + 2 * margin, robot.footprint_width + 2 * margin
    along_x = length >= width
    long, short = (length, width) if along_x else (width, length)
    n = math.ceil(long / short)
    offsets = (np.arange(n) + 0.5) * (long / n) - long / 2
    centres = np.column_stack([offsets, np.zeros(n)]) if along_x else np.column_stack([np.zeros(n), offsets])
    return centres, float(math.hypot(long / (2 * n), short / 2))


def quick_reachable(robot, grid, clearance, points, rng, cfg: BasePoseConfig | None = None):
    """For N target points (N x 3 world, m): ``(reachable per point, poses)`` where a point is
    reachable if some candidate pose (the module docstring's rings and bearings) has its footprint
    surely free by ``footprint_discs``, its centre traversable for ``agent_radius`` and its ring
    IK-feasible; ``poses`` (M x 3) are all such poses. Conservative, vectorised: for choosing among
    many candidate points, each of which is then checked exactly by ``feasible_base_poses``."""
    cfg = cfg or BasePoseConfig()
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    ok_points = np.zeros(len(points), dtype=bool)
    found = []
    bearings = float(rng.uniform(0.0, 2.0 * math.pi / cfg.num_bearings)) + np.arange(cfg.num_bearings) * (
        2.0 * math.pi / cfg.num_bearings
    )
    centres, radius = footprint_discs(robot, cfg.footprint_margin)
    unit = np.stack([np.cos(bearings), np.sin(bearings)], axis=1)  # B x 2, from base to target
    thetas = np.array([heading_to_face((0.0, 0.0), u, robot.arm.mount_angle) for u in unit])
    c, s = np.cos(thetas), np.sin(thetas)
    disc_offsets = np.stack(
        [
            c[:, None] * centres[:, 0] - s[:, None] * centres[:, 1],
            s[:, None] * centres[:, 0] + c[:, None] * centres[:, 1],
        ],
        axis=-1,
    )  # B x n x 2
    heights = np.round(points[:, 2], 4)
    for height in np.unique(heights):
        idx = np.flatnonzero(heights == height)
        for fraction in cfg.reach_fractions:
            ring = ring_reachable(robot, float(fraction), float(height), cfg.ik_tolerance)
            if ring is None:
                continue
            bases = points[idx, None, :2] - ring[0] * unit[None]  # P x B x 2
            ok = _clearance_at(grid, clearance, bases.reshape(-1, 2)) >= robot.agent_radius
            for k in range(len(centres)):
                discs = (bases + disc_offsets[None, :, k]).reshape(-1, 2)
                ok &= _clearance_at(grid, clearance, discs) >= radius
            ok = ok.reshape(len(idx), -1)
            ok_points[idx] |= ok.any(axis=1)
            p, b = np.nonzero(ok)
            found.append(np.column_stack([bases[p, b], thetas[b]]))
    return ok_points, (np.concatenate(found) if found else np.zeros((0, 3)))


def _clearance_at(grid, clearance: np.ndarray, xy: np.ndarray) -> np.ndarray:
    rows, cols = grid.cells_of(xy)
    inside = grid.inside(rows, cols)
    out = np.zeros(len(rows), dtype=np.float32)
    out[inside] = clearance[rows[inside], cols[inside]]
    return out

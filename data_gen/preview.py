"""``unilm-nav gen --preview``: a contact sheet of a few labelled episodes, to eyeball the labels.

One row per episode: the K views with their view score (the best framed in green), the best view
with the affordance pixel (red dot) and the task / instruction, and a top-down sketch (occupied
cells dark grey, cells the robot's disc cannot be centred on light grey, the driven path blue, the
view poses as arrows with the best in green, the feasible base poses as orange dots, the labelled
pose as a red footprint with its heading, the target as a red ring). Rejected episodes get a line
with the reason.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np

THUMB_H = 220
HEADER = 22


def _text(
    image: np.ndarray, text: str, xy: tuple[int, int], scale: float = 0.45, colour=(255, 255, 255)
) -> None:
    import cv2

    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    x, y = xy
    cv2.rectangle(image, (x, y - h - 3), (x + w + 4, y + base), (0, 0, 0), -1)
    cv2.putText(image, text, (x + 2, y), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)


def _thumb(rgb: np.ndarray) -> np.ndarray:
    import cv2

    h, w = rgb.shape[:2]
    return cv2.resize(rgb, (max(1, round(w * THUMB_H / h)), THUMB_H), interpolation=cv2.INTER_AREA)


def top_down(labelled, size: int = THUMB_H) -> np.ndarray:
    """The sketch described in the module docstring, ``size`` x ``size`` RGB."""
    import cv2

    from . import navigation

    rendered, labels = labelled.rendered, labelled.labels
    grid = rendered.grid
    from unilm_nav.engine.robots import get_robot

    robot = get_robot(rendered.robot)
    h, w = grid.shape
    scale = size / max(h, w)
    image = np.full((size, size, 3), 255, dtype=np.uint8)
    blocked = ~navigation.traversable(grid, robot.agent_radius)
    cells = np.where(grid.occupied[..., None], 90, np.where(blocked[..., None], 205, 255)).astype(np.uint8)
    cells = np.repeat(cells, 3, axis=2)[::-1]  # rows along +y: flip so +y is up
    image[: round(h * scale), : round(w * scale)] = cv2.resize(
        cells, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_NEAREST
    )

    def px(x: float, y: float) -> tuple[int, int]:
        return (
            round((x - grid.origin[0]) / grid.resolution * scale),
            round((h - (y - grid.origin[1]) / grid.resolution) * scale),
        )

    path = rendered.approach.path.waypoints
    cv2.polylines(
        image, [np.array([px(*p) for p in path], dtype=np.int32)], False, (40, 90, 230), 1, cv2.LINE_AA
    )
    for x, y, _ in labels.base_pose.feasible["poses_world"]:
        cv2.circle(image, px(x, y), 1, (255, 150, 0), -1)
    for k, (x, y, theta) in enumerate(o.base_pose for o in labelled.episode.observations):
        colour = (0, 170, 0) if k == labels.view.best_view else (80, 80, 80)
        tip = px(x + 0.3 * math.cos(theta), y + 0.3 * math.sin(theta))
        cv2.arrowedLine(image, px(x, y), tip, colour, 1, cv2.LINE_AA, tipLength=0.35)
    gx, gy, gt = labels.base_pose.pose_world
    half_l, half_w = robot.footprint_length / 2, robot.footprint_width / 2
    c, s = math.cos(gt), math.sin(gt)
    corners = [
        (gx + c * a - s * b, gy + s * a + c * b)
        for a, b in ((half_l, half_w), (-half_l, half_w), (-half_l, -half_w), (half_l, -half_w))
    ]
    cv2.polylines(
        image, [np.array([px(*p) for p in corners], dtype=np.int32)], True, (220, 0, 0), 1, cv2.LINE_AA
    )
    cv2.arrowedLine(
        image, px(gx, gy), px(gx + 0.3 * c, gy + 0.3 * s), (220, 0, 0), 1, cv2.LINE_AA, tipLength=0.35
    )
    cv2.circle(image, px(*labels.target_world[:2]), 4, (220, 0, 0), 1, cv2.LINE_AA)
    return image


def episode_row(labelled) -> np.ndarray:
    """One contact-sheet row for a labelled episode (module docstring)."""
    import cv2
    from unilm_nav.engine.overlay import draw_red_dot

    labels, episode = labelled.labels, labelled.episode
    tiles = []
    for k, obs in enumerate(episode.observations):
        tile = _thumb(obs.rgb)
        best = k == labels.view.best_view
        cv2.rectangle(
            tile,
            (0, 0),
            (tile.shape[1] - 1, tile.shape[0] - 1),
            (0, 200, 0) if best else (60, 60, 60),
            4 if best else 1,
        )
        _text(tile, f"{k}: {labels.view.scores[k]:.2f}", (4, 16))
        tiles.append(tile)
    dot = _thumb(draw_red_dot(episode.observations[labels.view.best_view].rgb, *labels.pixel))
    _text(dot, "affordance", (4, 16))
    tiles += [dot, top_down(labelled)]
    row = np.concatenate(tiles, axis=1)
    header = np.full((HEADER, row.shape[1], 3), 30, dtype=np.uint8)
    task = episode.task
    words = task.instruction or f"{task.kind} the {task.object_name} from the {task.receptacle_name}"
    pose = labels.base_pose
    _text(
        header,
        f"{episode.episode_id}: {words} | pose ({pose.pose_local[0]:.2f}, {pose.pose_local[1]:.2f}, "
        f"{pose.pose_local[2]:.2f}) reach {pose.reach_fraction:.0%} | feasible "
        f"{pose.feasible['counts'].get('reachable', 0)}",
        (4, 16),
        scale=0.42,
    )
    return np.concatenate([header, row], axis=0)


def contact_sheet(outcomes: Iterable[tuple[int, str, object]], path: str | Path) -> Path:
    """Write the rows of ``(scene index, task, LabelledEpisode | LabelError)`` as one PNG."""
    from PIL import Image

    from .labels.errors import LabelError

    rows = []
    for index, task, outcome in outcomes:
        if isinstance(outcome, LabelError):
            line = np.full((HEADER, 10, 3), 60, dtype=np.uint8)
            rows.append((line, f"scene {index} {task}: rejected ({outcome.reason})"))
        else:
            rows.append((episode_row(outcome), None))
    width = max((r.shape[1] for r, text in rows if text is None), default=800)
    strips = []
    for row, text in rows:
        if text is not None:
            row = np.full((HEADER, width, 3), 60, dtype=np.uint8)
            _text(row, text, (4, 16), colour=(255, 200, 200))
        strips.append(np.pad(row, ((0, 4), (0, width - row.shape[1]), (0, 0)), constant_values=255))
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate(strips, axis=0)).save(out)
    return out


def write_preview(cfg, indices: Iterable[int], path: str | Path) -> Path:
    """Label scenes ``indices`` of dataset ``cfg`` (a ``DatasetConfig``) and write their contact sheet."""
    from .scene_job import labelled_episodes

    outcomes = [
        (index, task, outcome) for index in indices for task, outcome in labelled_episodes(cfg, index)
    ]
    return contact_sheet(outcomes, path)

"""Failure cards and the failure gallery: what the method saw and did, next to what the labels say.

A card (written by the worker that scored the episode, while the images exist) shows, for the leg
that failed, the chosen view with the method's point (red) and the label's point (green, when the
views are the same), and a top-down map of the occupancy grid with where the robot stood (grey),
the method's goal pose (red arrow), the label pose (green arrow) and the target point (blue). The
gallery puts the first few cards of a run, in split order, on one PNG with each episode's key and
its attributed stage and reason.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

CARD_HEIGHT = 320


def card_name(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", key) + ".png"


def _resize(image: np.ndarray, height: int) -> np.ndarray:
    import cv2

    scale = height / image.shape[0]
    return cv2.resize(image, (max(1, round(image.shape[1] * scale)), height), interpolation=cv2.INTER_AREA)


def _view_panel(leg, goal) -> np.ndarray:
    import cv2

    view = (
        goal.view
        if goal.view is not None and 0 <= goal.view < leg.episode.num_views
        else leg.episode.num_views - 1
    )
    image = np.ascontiguousarray(leg.episode.observations[view].rgb.copy())
    radius = max(3, image.shape[0] // 80)
    if view == leg.labels.view.best_view:
        cv2.circle(image, tuple(int(v) for v in leg.labels.pixel), radius, (0, 200, 0), -1)
    if goal.pixel is not None and all(math.isfinite(v) for v in goal.pixel):
        cv2.circle(image, tuple(int(v) for v in goal.pixel), radius, (230, 0, 0), -1)
    cv2.putText(image, f"view {view}", (5, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2)
    return _resize(image, CARD_HEIGHT)


def _map_panel(leg, goal) -> np.ndarray:
    import cv2

    grid = leg.rendered.grid
    scale = 4  # pixels per cell
    image = np.where(grid.occupied[::-1, :, None], 60, 235).astype(np.uint8).repeat(3, axis=2)
    image = np.ascontiguousarray(
        cv2.resize(image, (image.shape[1] * scale, image.shape[0] * scale), interpolation=cv2.INTER_NEAREST)
    )
    h = image.shape[0]

    def px(x, y):
        c = (x - grid.origin[0]) / grid.resolution * scale
        r = h - (y - grid.origin[1]) / grid.resolution * scale
        return round(c), round(r)

    def arrow(pose, colour):
        x, y, theta = pose
        tip = (x + 0.3 * math.cos(theta), y + 0.3 * math.sin(theta))
        cv2.arrowedLine(image, px(x, y), px(*tip), colour, 2, tipLength=0.35)

    for x, y, _ in leg.rendered.approach.view_poses:
        cv2.circle(image, px(x, y), 3, (150, 150, 150), -1)
    arrow(leg.labels.base_pose.pose_world, (0, 170, 0))
    if goal.pose_world is not None:
        arrow(goal.pose_world, (230, 0, 0))
    target = goal.target_world if goal.target_world is not None else leg.labels.target_world
    cv2.circle(image, px(*target[:2]), 4, (0, 0, 230), -1)
    return _resize(image, CARD_HEIGHT)


def write_card(path: str | Path, leg, goal) -> Path:
    """The card of ``leg`` (an ``episodes.Leg``) and the method's ``goal`` as a PNG."""
    from PIL import Image

    card = np.concatenate(
        [_view_panel(leg, goal), np.full((CARD_HEIGHT, 6, 3), 255, np.uint8), _map_panel(leg, goal)], axis=1
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(card).save(path)
    return path


def plot_gallery(cards: list[tuple[Path, str]], path: str | Path, columns: int = 2) -> Path | None:
    """``cards``: ``(card png, caption)`` pairs; None (nothing written) when there are none."""
    if not cards:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    rows = math.ceil(len(cards) / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(7 * columns, 3.4 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, (card, caption) in zip(axes.ravel(), cards):
        ax.imshow(np.asarray(Image.open(card)))
        ax.set_title(caption, fontsize=7, wrap=True)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path

"""Failure cards and the failure gallery: what the method saw and did, next to what the labels say.

A card (written by the worker that scored the episode, while the images exist) shows, for the leg
that failed, the chosen view with the method's point (red dot) and the label's point (green ring,
when the views are the same), and the top-down map of the scene's true occupancy grid with where
the robot stood (grey arrows, the chosen view red), the method's target (red star) and goal pose
(blue footprint and heading, or an arrow clipped at the border with its distance when it lies off
the map), the label pose (green footprint and heading) and the label target (green ring), a scale
bar and a legend. The map is ``engine.map_drawing.draw_map`` (the one ``unilm-nav run``'s
``result.png`` draws), given the true grid and the label; ``unilm-nav demo``'s sheet
(``demo_picture``) draws the same map and views. The gallery puts the first few cards of a run, in
split order, on one PNG with each episode's key and its attributed stage and reason.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CARD_HEIGHT = 320  # px: the card's view and its square map
CARD_MARGIN, CARD_GAP = 8, 8  # px


def card_name(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", key) + ".png"


def _finite(values) -> bool:
    return values is not None and all(math.isfinite(float(v)) for v in values)


def label_pose(leg):
    """The leg's label base pose and label target (world) as ``map_drawing.LabelPose``."""
    from unilm_nav.engine.map_drawing import LabelPose

    labels = leg.labels
    target = labels.target_world if _finite(labels.target_world) else None
    return LabelPose(tuple(float(v) for v in labels.base_pose.pose_world), target)


def leg_result(leg, goal):
    """The method's ``goal`` for ``leg`` as the ``PipelineResult`` fields the map reads (chosen view,
    target, pose), so the benchmark's goal draws with the pipeline's map."""
    from unilm_nav.engine.pipeline_result import PipelineResult

    return PipelineResult(
        episode_id=leg.leg_id,
        preset="",
        robot=leg.episode.robot,
        task={},
        status="ok" if goal.ok else "failed",
        failed_stage=goal.failed_stage,
        failure=goal.failure,
        selected_view=goal.view,
        affordance_pixel=goal.pixel,
        target_world=goal.target_world,
        world_pose=goal.pose_world,
    )


def leg_map(leg, goal, width_px: int, height_px: int):
    """The leg's top-down map (``map_drawing.MapPanel``): the scene's true occupancy grid, the views,
    the method's target and goal, the label pose and target, the scale bar."""
    from unilm_nav.engine.map_drawing import draw_map

    return draw_map(
        leg.episode, leg_result(leg, goal), width_px, height_px, grid=leg.rendered.grid, label=label_pose(leg)
    )


def label_point_on(leg, index: int) -> bool:
    """Whether view ``index`` carries the label's point (it is the label's best view)."""
    return index == leg.labels.view.best_view and _finite(leg.labels.pixel)


def marked_view(leg, goal, index: int) -> np.ndarray:
    """View ``index`` as the method saw it (its ID drawn in), with the method's point (red dot) when
    it is the chosen view and the label's point (green ring) when it is the label's best view."""
    import cv2
    from unilm_nav.engine.map_drawing import LABEL
    from unilm_nav.engine.overlay import draw_red_dot, draw_view_id

    image = np.ascontiguousarray(draw_view_id(leg.episode.observations[index].rgb, index))
    labels = leg.labels
    if label_point_on(leg, index):
        radius = max(6, round(min(image.shape[:2]) / 28))
        centre = tuple(int(round(v - 0.5)) for v in labels.pixel)
        cv2.circle(image, centre, radius, (255, 255, 255), 4, cv2.LINE_AA)
        cv2.circle(image, centre, radius, LABEL, 2, cv2.LINE_AA)
    if index == goal.view and _finite(goal.pixel):  # the red dot last: on top of the ring when they meet
        image = draw_red_dot(image, *goal.pixel)
    return image


def legend_entries(goal, panel, label_point: bool) -> list[tuple[str, tuple, str]]:
    """The legend's ``(glyph, colour, text)`` entries for a leg's views and ``panel``: only what is
    drawn (``label_point``: whether a view shown carries the label's point)."""
    from unilm_nav.engine.map_drawing import ARM, CHOSEN, GOAL, LABEL, OBSTACLE, TARGET, VIEW

    entries = []
    if goal.view is not None:
        entries.append(("dot", CHOSEN, "method's point"))
    if label_point:
        entries.append(("ring", LABEL, "label's point"))
    entries.append(("arrow", VIEW, "base pose of view k"))
    if goal.view is not None:
        entries.append(("arrow", CHOSEN, "chosen view"))
    if _finite(goal.target_world):
        entries.append(("star", TARGET, "method's target"))
    if panel.goal is not None and panel.goal.on_map:
        entries += [("box", GOAL, "goal pose"), ("line", ARM, "arm direction, max reach")]
    elif panel.goal is not None:
        entries.append(("dashed", GOAL, "goal off the map: arrow towards it"))
    entries += [
        ("box", LABEL, "label pose"),
        ("ring", LABEL, "label target"),
        ("square", OBSTACLE, "obstacles (true grid)"),
    ]
    return entries


@dataclass(frozen=True)
class Card:
    """A card's pixels (H x W x 3 uint8 RGB), its boxes (card pixels) and the map it holds."""

    image: np.ndarray
    view: object  # engine.result_layout.Box of the chosen view
    map: object  # Box of the map
    legend: object  # Box of the legend band
    panel: object  # engine.map_drawing.MapPanel


def render_card(leg, goal) -> Card:
    """The card of ``leg`` (an ``episodes.Leg``) and the method's ``goal``: chosen view | map, legend below.

    No chosen view (the method named none, or one out of range): the last view, where the robot stands."""
    import cv2
    from unilm_nav.engine.picture_text import draw_texts
    from unilm_nav.engine.result_layout import LEGEND_LINE_HEIGHT, Box
    from unilm_nav.engine.visualize import draw_legend, legend_rows

    views = leg.episode.num_views
    index = goal.view if goal.view is not None and 0 <= goal.view < views else views - 1
    view = marked_view(leg, goal, index)
    view_width = max(1, round(view.shape[1] * CARD_HEIGHT / view.shape[0]))
    view = cv2.resize(view, (view_width, CARD_HEIGHT), interpolation=cv2.INTER_AREA)
    view_box = Box(CARD_MARGIN, CARD_MARGIN, view_width, CARD_HEIGHT)
    map_box = Box(view_box.right + CARD_GAP, CARD_MARGIN, CARD_HEIGHT, CARD_HEIGHT)
    width = map_box.right + CARD_MARGIN
    panel = leg_map(leg, goal, map_box.width, map_box.height)
    rows = legend_rows(legend_entries(goal, panel, label_point_on(leg, index)), width - 2 * CARD_MARGIN)
    legend = Box(
        CARD_MARGIN, map_box.bottom + CARD_GAP, width - 2 * CARD_MARGIN, len(rows) * LEGEND_LINE_HEIGHT
    )
    image = np.full((legend.bottom + CARD_MARGIN, width, 3), 255, np.uint8)
    image[view_box.y : view_box.bottom, view_box.x : view_box.right] = view
    image[map_box.y : map_box.bottom, map_box.x : map_box.right] = panel.image
    texts: list = []
    draw_legend(image, legend, rows, texts)
    return Card(draw_texts(image, texts), view_box, map_box, legend, panel)


def write_card(path: str | Path, leg, goal) -> Path:
    """The card of ``leg`` (an ``episodes.Leg``) and the method's ``goal`` as a PNG (``render_card``)."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(render_card(leg, goal).image).save(path, format="PNG")
    return path


def plot_gallery(cards: list[tuple[Path, str]], path: str | Path, columns: int = 2) -> Path | None:
    """``cards``: ``(card png, caption)`` pairs; None (nothing written) when there are none."""
    if not cards:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    images = [np.asarray(Image.open(card).convert("RGB")) for card, _ in cards]
    aspect = max(image.shape[0] / image.shape[1] for image in images)  # a row as tall as its tallest card
    rows = math.ceil(len(cards) / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(7 * columns, (7 * aspect + 0.5) * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, image, (_, caption) in zip(axes.ravel(), images, cards):
        ax.imshow(image)
        ax.set_title(caption, fontsize=7, wrap=True)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path

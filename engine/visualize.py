"""The result picture ``result.png``: the K views (the chosen one framed, with the red dot) and the goal
pose on a top-down map, with the task and the outcome in text bands above and the legend below.

Why it is drawn in pixels and not with matplotlib's layout: the boxes are planned first
(``result_layout``: a row for portrait views, a grid for landscape ones, text never over an image),
the map keeps the goal in sight and carries a scale bar (``map_drawing``), and the returned
``ResultPicture`` says what went where, so tests check the picture itself. Same input, same bytes.
``paste_view``, ``legend_rows`` and ``draw_legend`` also draw ``unilm-nav demo``'s sheet (eval's
``demo_picture``); ``draw_view_panel`` draws one view on a matplotlib axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .episode import Episode
from .map_drawing import ARM, CHOSEN, GOAL, OBSTACLE, TARGET, VIEW, GoalMark, MapPanel, draw_map
from .map_frame import metres_label, scale_bar_length_m
from .overlay import draw_red_dot, draw_view_id
from .picture_text import Colour, draw_texts, text_width, wrap
from .pipeline_result import PipelineResult
from .result_layout import CAPTION_LINE_HEIGHT, LEGEND_LINE_HEIGHT, Box, SheetLayout, plan_sheet

TITLE_SIZE, CAPTION_SIZE, LABEL_SIZE, LEGEND_SIZE = 20, 16, 15, 14
BLACK: Colour = (0, 0, 0)
OK_GREEN: Colour = (0, 125, 40)
FAILED_RED: Colour = (200, 0, 0)
WARNING: Colour = (170, 85, 0)
FRAME_GREY: Colour = (150, 150, 150)
LEGEND_GLYPH_PX = 30


@dataclass(frozen=True)
class ResultPicture:
    """``image`` (H x W x 3 uint8 RGB), the ``layout`` it was drawn in, the ``map`` panel's record (its
    pixels sit at ``layout.map``) and the ``legend``'s texts."""

    image: np.ndarray
    layout: SheetLayout
    map: MapPanel
    legend: tuple[str, ...]


def view_with_marks(rgb: np.ndarray, index: int, chosen: bool, pixel) -> np.ndarray:
    """View ``index`` as the model saw it (its ID drawn in), with the red dot at ``pixel`` (u, v) on the
    chosen view; a missing or non-finite pixel draws no dot."""
    image = draw_view_id(rgb, index)
    if chosen and pixel is not None and all(math.isfinite(v) for v in pixel):
        image = draw_red_dot(image, *pixel)
    return image


def draw_view_panel(ax, rgb: np.ndarray, index: int, chosen: bool, pixel, title: str) -> None:
    """One remembered view on a matplotlib ``ax`` (``unilm-nav demo``): ``view_with_marks``, a red frame
    and "(chosen)" on the chosen one."""
    ax.imshow(view_with_marks(rgb, index, chosen, pixel))
    ax.set_xticks([]), ax.set_yticks([])
    for spine in ax.spines.values():
        spine.set_edgecolor("red" if chosen else "grey")
        spine.set_linewidth(4 if chosen else 1)
    ax.set_title(title + (" (chosen)" if chosen else ""), fontsize=9, color="red" if chosen else "black")


def _caption(episode: Episode, result: PipelineResult, note: str, width: int) -> list[tuple[str, Colour]]:
    """The caption's lines: the instruction, the outcome (goal pose or failure), pose problems, ``note``."""
    lines: list[tuple[str, Colour]] = []
    if episode.task.instruction:
        for line in wrap(f"instruction: {episode.task.instruction}", CAPTION_SIZE, width, max_lines=2):
            lines.append((line, BLACK))
    if result.ok:
        status = f"{result.preset}: ok"
        if result.world_pose is not None:
            status += " · goal (x, y, θ) = ({:.3f}, {:.3f}, {:.3f})".format(*result.world_pose)
            status += f" in '{result.world_frame}'"
        if result.arm_reach is not None:
            status += f" · arm reach {result.arm_reach:.2f} m"
        if result.arm_lift is not None:
            status += f", lift {result.arm_lift:.2f} m"
        lines += [(line, OK_GREEN) for line in wrap(status, CAPTION_SIZE, width, max_lines=2)]
    else:
        status = f"{result.preset}: FAILED at {result.failed_stage}: {result.failure}"
        lines += [(line, FAILED_RED) for line in wrap(status, CAPTION_SIZE, width, max_lines=4)]
    if result.pose_problems:
        problems = "pose check: " + "; ".join(result.pose_problems)
        lines += [(line, WARNING) for line in wrap(problems, CAPTION_SIZE, width, max_lines=2)]
    if note:
        lines += [(line, BLACK) for line in wrap(note, CAPTION_SIZE, width, max_lines=2)]
    return lines


def _legend_entries(result: PipelineResult, goal: GoalMark | None) -> list[tuple[str, Colour, str]]:
    """The legend's ``(glyph, colour, text)`` entries: only for what this map shows."""
    entries = [("arrow", VIEW, "base pose of view k")]
    if result.selected_view is not None:
        entries.append(("arrow", CHOSEN, "chosen view"))
    if result.target_world is not None:
        entries.append(("star", TARGET, "target"))
    if goal is not None and goal.on_map:
        entries += [
            ("box", GOAL, "goal footprint"),
            ("arrow", GOAL, "goal heading"),
            ("line", ARM, "arm direction, max reach"),
        ]
    elif goal is not None:
        entries.append(("dashed", GOAL, "goal off the map: arrow towards it"))
    entries.append(("square", OBSTACLE, "obstacles (depth)"))
    return entries


def legend_rows(entries, width: int) -> list[list[tuple[str, Colour, str]]]:
    """``(glyph, colour, text)`` entries broken into rows that fit ``width`` px."""
    rows: list[list] = [[]]
    used = 0
    for entry in entries:
        size = LEGEND_GLYPH_PX + 6 + text_width(entry[2], LEGEND_SIZE) + 22
        if rows[-1] and used + size > width:
            rows.append([])
            used = 0
        rows[-1].append(entry)
        used += size
    return rows


def _glyph(image: np.ndarray, kind: str, colour: Colour, x: int, y: int) -> None:
    """A legend glyph in the ``LEGEND_GLYPH_PX`` x 16 px box at ``(x, y)``: arrow, dashed, star, box,
    line, dot (filled disc, white rim), ring (a circle), else a filled square."""
    right, mid = x + LEGEND_GLYPH_PX - 2, y + 8
    if kind in ("arrow", "dashed"):
        if kind == "dashed":
            for start in range(x, right - 12, 7):
                cv2.line(image, (start, mid), (start + 3, mid), colour, 1)
        else:
            cv2.line(image, (x, mid), (right - 8, mid), colour, 2)
        cv2.fillPoly(
            image, [np.array([(right, mid), (right - 9, mid - 5), (right - 9, mid + 5)], np.int32)], colour
        )
    elif kind == "star":
        cv2.drawMarker(image, (x + 14, mid), colour, cv2.MARKER_STAR, 16, 2, cv2.LINE_AA)
    elif kind == "box":
        cv2.rectangle(image, (x + 4, y + 1), (right - 4, y + 15), colour, 2)
    elif kind == "dot":
        cv2.circle(image, (x + 14, mid), 7, (255, 255, 255), -1, cv2.LINE_AA)
        cv2.circle(image, (x + 14, mid), 5, colour, -1, cv2.LINE_AA)
    elif kind == "ring":
        cv2.circle(image, (x + 14, mid), 7, colour, 2, cv2.LINE_AA)
    elif kind == "line":
        cv2.line(image, (x, mid), (right - 4, mid), colour, 2)
        cv2.circle(image, (right - 4, mid), 3, colour, -1)
    else:
        cv2.rectangle(image, (x + 6, y + 1), (x + 20, y + 15), colour, -1)


def draw_legend(image: np.ndarray, band: Box, rows, texts: list) -> None:
    """The legend's glyphs onto ``image`` in ``band``, its words appended to ``texts``."""
    for row, entries in enumerate(rows):
        x, y = band.x, band.y + row * LEGEND_LINE_HEIGHT + 5
        for kind, colour, label in entries:
            _glyph(image, kind, colour, x, y)
            texts.append(((x + LEGEND_GLYPH_PX + 6, y - 1), label, LEGEND_SIZE, BLACK, False))
            x += LEGEND_GLYPH_PX + 6 + text_width(label, LEGEND_SIZE) + 22


def paste_view(image: np.ndarray, box: Box, view: np.ndarray, chosen: bool) -> None:
    """``view`` fitted into ``box`` (aspect kept, centred), framed red when chosen, else grey."""
    scale = min(box.width / view.shape[1], box.height / view.shape[0])
    w, h = max(1, round(view.shape[1] * scale)), max(1, round(view.shape[0] * scale))
    thumb = cv2.resize(view, (w, h), interpolation=cv2.INTER_AREA)
    x, y = box.x + (box.width - w) // 2, box.y + (box.height - h) // 2
    image[y : y + h, x : x + w] = thumb
    width = 4 if chosen else 1
    cv2.rectangle(image, (x, y), (x + w - 1, y + h - 1), CHOSEN if chosen else FRAME_GREY, width)


def render_result(episode: Episode, result: PipelineResult, note: str = "") -> ResultPicture:
    """The picture of one pipeline run, as pixels plus the boxes and the map record they came from."""
    first = episode.observations[0].rgb
    k = episode.num_views
    width = plan_sheet(k, first.shape[1], first.shape[0]).caption.width
    task = episode.task
    title = wrap(
        f"{task.kind} '{task.object_name}' / '{task.receptacle_name}' · {episode.robot} · {episode.episode_id}",
        TITLE_SIZE,
        width,
        bold=True,
        max_lines=1,
    )[0]
    caption = _caption(episode, result, note, width)
    layout = plan_sheet(k, first.shape[1], first.shape[0], caption_lines=len(caption))
    panel = draw_map(episode, result, layout.map.width, layout.map.height)  # band lines leave the map's size
    entries = _legend_entries(result, panel.goal)
    legend = legend_rows(entries, width)
    layout = plan_sheet(
        k, first.shape[1], first.shape[0], caption_lines=len(caption), legend_lines=len(legend)
    )

    image = np.full((layout.height, layout.width, 3), 255, dtype=np.uint8)
    texts: list = [((layout.title.x, layout.title.y + 3), title, TITLE_SIZE, BLACK, True)]
    for i, (line, colour) in enumerate(caption):
        texts.append(
            (
                (layout.caption.x, layout.caption.y + i * CAPTION_LINE_HEIGHT + 2),
                line,
                CAPTION_SIZE,
                colour,
                False,
            )
        )
    for i, (obs, box, label) in enumerate(zip(episode.observations, layout.views, layout.view_labels)):
        chosen = i == result.selected_view
        paste_view(image, box, view_with_marks(obs.rgb, i, chosen, result.affordance_pixel), chosen)
        name = f"view {i} (chosen)" if chosen else f"view {i}"
        texts.append(((label.x + 2, label.y + 3), name, LABEL_SIZE, CHOSEN if chosen else BLACK, chosen))
    box = layout.map
    image[box.y : box.bottom, box.x : box.right] = panel.image
    grid = metres_label(scale_bar_length_m(panel.frame))
    map_name = wrap(
        f"top-down map (x →, y ↑), grid {grid}",
        LABEL_SIZE,
        layout.map_label.width - 4,
        max_lines=1,
    )[0]
    texts.append(((layout.map_label.x + 2, layout.map_label.y + 3), map_name, LABEL_SIZE, BLACK, False))
    draw_legend(image, layout.legend, legend, texts)
    return ResultPicture(draw_texts(image, texts), layout, panel, tuple(entry[2] for entry in entries))


def draw_result(episode: Episode, result: PipelineResult, path: str | Path, note: str = "") -> Path:
    """Write ``render_result``'s picture to ``path`` as a PNG (no display, no matplotlib figure)."""
    from PIL import Image

    path = Path(path)
    Image.fromarray(render_result(episode, result, note).image).save(path, format="PNG")
    return path

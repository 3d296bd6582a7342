"""The top-down map of ``result.png``: obstacles seen in depth, where the robot stood for each view,
the target, and the goal pose, with a metric grid and a scale bar; for a benchmark card
(``unilm-nav demo``, eval's failure cards) also the label pose and the label target (``LabelPose``),
over a given occupancy grid (the scene's true one) instead of the one seen in depth.

Why the goal is always drawn: a goal off the map is the one a reader most needs to see (the model
sent the robot somewhere else), and it used to vanish. Here a goal outside the frame
(``map_frame``) becomes an arrow clipped at the border, on the line from the target (else the
chosen view, else the map's centre) towards it, with its distance from there in metres. The record
``MapPanel`` says where the scale bar and the goal were drawn, so tests read the pixels there.

Drawing is cv2 (shapes) then Pillow (text) on a numpy array: same input, same pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .episode import Episode
from .geometry.occupancy import OccupancyGrid
from .map_frame import MapFrame, border_point, map_frame_for, metres_label, scale_bar_length_m
from .picture_text import Colour, draw_texts, text_width
from .pipeline_result import PipelineResult

BACKGROUND: Colour = (255, 255, 255)
GRID: Colour = (226, 226, 226)
GRID_TEXT: Colour = (120, 120, 120)
OBSTACLE: Colour = (190, 190, 190)
BORDER: Colour = (90, 90, 90)
VIEW: Colour = (100, 100, 100)
CHOSEN: Colour = (220, 30, 30)
TARGET: Colour = (220, 30, 30)
GOAL: Colour = (25, 90, 225)
ARM: Colour = (240, 145, 0)
SCALE: Colour = (0, 0, 0)
LABEL: Colour = (0, 150, 60)
OFF_MAP_ARROW_PX = 56  # length of the arrow that points at an off-map goal
SCALE_BAR_HEIGHT_PX = 6
SCALE_BAR_INSET_PX = 14  # from the map's left and bottom edges to the bar
AVOID_PX = 12  # the off-map goal's label keeps this far from its anchor's mark (the target star)


@dataclass(frozen=True)
class ScaleBar:
    """The scale bar as drawn: ``length_px`` pixels of colour ``SCALE`` from column ``left`` on the rows
    ``top .. top + SCALE_BAR_HEIGHT_PX - 1`` of the map, standing for ``length_m`` metres."""

    length_m: float
    left: int
    top: int
    length_px: int


@dataclass(frozen=True)
class GoalMark:
    """Where the goal pose was drawn. On the map, ``pixel`` is its base centre; off it, the tip of the
    arrow on the border, and ``distance_m`` its distance (metres, in the floor plane) from ``anchor``
    (``"target"``, ``"view K"`` or ``"map centre"``), which ``label`` writes beside the arrow that
    runs from ``arrow_tail`` to ``pixel``."""

    on_map: bool
    pixel: tuple[int, int]
    distance_m: float = 0.0
    anchor: str = ""
    label: str = ""
    arrow_tail: tuple[int, int] | None = None


@dataclass(frozen=True)
class LabelPose:
    """What the benchmark's labels say, drawn beside the method's answer: the label base pose
    ``(x, y, theta)`` (world, m, rad) and the label target ``(x, y, z)`` (world, m), when known."""

    pose_world: tuple[float, float, float]
    target_world: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class MapPanel:
    """The map as an H x W x 3 uint8 RGB ``image``, the ``frame`` it was drawn in, and what is where:
    ``label`` is the label pose's base centre pixel (``None`` without a ``LabelPose``)."""

    image: np.ndarray
    frame: MapFrame
    scale_bar: ScaleBar
    goal: GoalMark | None
    label: tuple[int, int] | None = None


def _finite(values) -> bool:
    return values is not None and all(math.isfinite(float(v)) for v in values)


def _px(frame: MapFrame, x: float, y: float) -> tuple[int, int]:
    column, row = frame.to_pixel(x, y)
    return int(math.floor(column)), int(math.floor(row))


def _arrow(image, tail, tip, colour: Colour, thickness: int, head_px: int) -> None:
    """A shaft from ``tail`` to a filled head whose point is exactly pixel ``tip`` (no antialiasing on
    the head, so the tip pixel has the arrow's colour)."""
    dx, dy = tip[0] - tail[0], tip[1] - tail[1]
    length = math.hypot(dx, dy)
    if length < 1:
        cv2.circle(image, tip, thickness + 1, colour, -1)
        return
    ux, uy = dx / length, dy / length
    head = min(head_px, length)
    base = (tip[0] - ux * head, tip[1] - uy * head)
    half = head * 0.45
    corners = np.array(
        [tip, (base[0] - uy * half, base[1] + ux * half), (base[0] + uy * half, base[1] - ux * half)]
    )
    cv2.line(image, tuple(tail), (round(base[0]), round(base[1])), colour, thickness, cv2.LINE_AA)
    cv2.fillPoly(image, [np.round(corners).astype(np.int32)], colour)


def _dashed(image, start, end, colour: Colour, dash_px: int = 7, gap_px: int = 5) -> None:
    dx, dy = end[0] - start[0], end[1] - start[1]
    length = math.hypot(dx, dy)
    steps = np.arange(0.0, length, dash_px + gap_px)
    for s in steps:
        e = min(length, s + dash_px)
        a = (round(start[0] + dx * s / length), round(start[1] + dy * s / length))
        b = (round(start[0] + dx * e / length), round(start[1] + dy * e / length))
        cv2.line(image, a, b, colour, 1, cv2.LINE_AA)


def _obstacles(image: np.ndarray, frame: MapFrame, episode: Episode, grid: OccupancyGrid | None) -> None:
    """Paint ``grid``'s occupied cells, else those the K depth images see (the grid the pose check uses)."""
    from .pose_check import grid_from_depth

    if grid is None:
        grid = grid_from_depth([(o.depth, o.intrinsics, o.T_world_cam) for o in episode.observations])
    columns = frame.x_min + (np.arange(frame.width_px) + 0.5) / frame.px_per_m
    rows = frame.y_max - (np.arange(frame.height_px) + 0.5) / frame.px_per_m
    gc = np.floor((columns - grid.origin[0]) / grid.resolution).astype(np.int64)
    gr = np.floor((rows - grid.origin[1]) / grid.resolution).astype(np.int64)
    height, width = grid.occupied.shape
    ok_c, ok_r = (gc >= 0) & (gc < width), (gr >= 0) & (gr < height)
    occupied = np.zeros((frame.height_px, frame.width_px), dtype=bool)
    occupied[np.ix_(ok_r, ok_c)] = grid.occupied[np.ix_(gr[ok_r], gc[ok_c])]
    image[occupied] = OBSTACLE


def _grid_lines(image: np.ndarray, frame: MapFrame, step_m: float, texts: list) -> None:
    """Light lines every ``step_m`` metres, their world coordinates along the top and left edges."""
    first_x = math.ceil(frame.x_min / step_m)
    for i in range(first_x, math.floor(frame.x_max / step_m) + 1):
        column = _px(frame, i * step_m, 0.0)[0]
        cv2.line(image, (column, 0), (column, frame.height_px - 1), GRID, 1)
        if 30 < column < frame.width_px - 30:
            texts.append(((column + 3, 2), f"{i * step_m:g}", 11, GRID_TEXT, False))
    first_y = math.ceil(frame.y_min / step_m)
    for i in range(first_y, math.floor(frame.y_max / step_m) + 1):
        row = _px(frame, 0.0, i * step_m)[1]
        cv2.line(image, (0, row), (frame.width_px - 1, row), GRID, 1)
        if 24 < row < frame.height_px - 50:
            texts.append(((3, row + 1), f"{i * step_m:g}", 11, GRID_TEXT, False))


def _scale_bar(image: np.ndarray, frame: MapFrame, texts: list) -> ScaleBar:
    length_m = scale_bar_length_m(frame)
    length_px = round(length_m * frame.px_per_m)
    left, top = SCALE_BAR_INSET_PX, frame.height_px - SCALE_BAR_INSET_PX - SCALE_BAR_HEIGHT_PX
    label = metres_label(length_m)
    box_right = left + max(length_px, text_width(label, 13)) + 6
    cv2.rectangle(image, (left - 6, top - 22), (box_right, top + SCALE_BAR_HEIGHT_PX + 5), BACKGROUND, -1)
    cv2.rectangle(image, (left, top), (left + length_px - 1, top + SCALE_BAR_HEIGHT_PX - 1), SCALE, -1)
    texts.append(((left + (length_px - text_width(label, 13)) // 2, top - 19), label, 13, SCALE, True))
    return ScaleBar(length_m, left, top, length_px)


def _views(image: np.ndarray, frame: MapFrame, episode: Episode, chosen: int | None, texts: list) -> None:
    length_px = max(16, round(0.25 * frame.px_per_m))
    for k, obs in enumerate(episode.observations):
        x, y, theta = obs.base_pose
        tail = _px(frame, x, y)
        tip = (round(tail[0] + length_px * math.cos(theta)), round(tail[1] - length_px * math.sin(theta)))
        colour = CHOSEN if k == chosen else VIEW
        _arrow(image, tail, tip, colour, 2, 8)
        label = str(k)
        cx = tail[0] - 10 * math.cos(theta) - text_width(label, 12) / 2
        cy = tail[1] + 10 * math.sin(theta) - 8
        texts.append(((round(cx), round(cy)), label, 12, colour, k == chosen))


def _footprint(
    image: np.ndarray, frame: MapFrame, episode: Episode, pose, colour: Colour, thickness: int = 2
) -> None:
    """The robot's footprint rectangle at base pose ``(x, y, theta)`` (world)."""
    x, y, theta = (float(v) for v in pose)
    robot = episode.robot_config
    c, s = math.cos(theta), math.sin(theta)
    half_l, half_w = robot.footprint_length / 2, robot.footprint_width / 2
    corners = [(half_l, half_w), (-half_l, half_w), (-half_l, -half_w), (half_l, -half_w)]
    polygon = [frame.to_pixel(x + c * a - s * b, y + s * a + c * b) for a, b in corners]
    cv2.polylines(image, [np.round(polygon).astype(np.int32)], True, colour, thickness, cv2.LINE_AA)


def _label_pose(image: np.ndarray, frame: MapFrame, episode: Episode, label: LabelPose) -> tuple[int, int]:
    """The label target as a ring and the label pose as footprint and heading, in ``LABEL``; drawn
    under the method's marks and thicker, so a goal on the label pose shows the label as a rim."""
    if _finite(label.target_world):
        cv2.circle(image, _px(frame, *label.target_world[:2]), 11, LABEL, 2, cv2.LINE_AA)
    x, y, theta = (float(v) for v in label.pose_world)
    _footprint(image, frame, episode, label.pose_world, LABEL, 4)
    centre = _px(frame, x, y)
    heading_px = max(18, round(0.35 * frame.px_per_m))
    tip = (round(centre[0] + heading_px * math.cos(theta)), round(centre[1] - heading_px * math.sin(theta)))
    _arrow(image, centre, tip, LABEL, 6, 16)
    return centre


def _goal_on_map(image: np.ndarray, frame: MapFrame, episode: Episode, pose) -> GoalMark:
    x, y, theta = (float(v) for v in pose)
    robot = episode.robot_config
    c, s = math.cos(theta), math.sin(theta)
    _footprint(image, frame, episode, pose, GOAL)
    centre = _px(frame, x, y)
    arm = theta + robot.arm.mount_angle
    reach = _px(frame, x + robot.arm.max_reach * math.cos(arm), y + robot.arm.max_reach * math.sin(arm))
    cv2.line(image, centre, reach, ARM, 2, cv2.LINE_AA)
    cv2.circle(image, reach, 3, ARM, -1, cv2.LINE_AA)
    heading_px = max(18, round(0.35 * frame.px_per_m))
    tip = (round(centre[0] + heading_px * c), round(centre[1] - heading_px * s))
    _arrow(image, centre, tip, GOAL, 3, 11)
    return GoalMark(True, centre)


def _anchor(frame: MapFrame, episode: Episode, result: PipelineResult) -> tuple[tuple[float, float], str]:
    if _finite(result.target_world):
        return (float(result.target_world[0]), float(result.target_world[1])), "target"
    view = result.selected_view
    if view is not None and 0 <= view < episode.num_views:
        x, y, _ = episode.observations[view].base_pose
        return (x, y), f"view {view}"
    return ((frame.x_min + frame.x_max) / 2, (frame.y_min + frame.y_max) / 2), "map centre"


def _beside(tail, tip, label: str, frame: MapFrame, avoid=()) -> tuple[int, int]:
    """Top-left of ``label`` (14 px bold) next to the arrow ``tail`` -> ``tip``, inside the map: beside
    its middle or its tail, or behind its tail (or up to 32 px further out), whichever is clear of the
    arrow (and of the pixels ``avoid``, by ``AVOID_PX``) with the least shift to stay inside the map."""
    width, height = text_width(label, 14, True), 18
    dx, dy = tip[0] - tail[0], tip[1] - tail[1]
    span = max(1e-9, math.hypot(dx, dy))
    ux, uy = dx / span, dy / span
    arrow = [(tail[0] + dx * t, tail[1] + dy * t) for t in np.linspace(0.0, 1.0, 12)]
    candidates = []
    for along, nx, ny in (
        (0.5, -uy, ux),
        (0.5, uy, -ux),
        (0.0, -uy, ux),
        (0.0, uy, -ux),
        (0.0, -ux, -uy),
    ):
        for extra in (0, 16, 32):  # further out, when nearer would cover something
            reach = abs(nx) * width / 2 + abs(ny) * height / 2 + 8 + extra
            x = tail[0] + dx * along + nx * reach - width / 2
            y = tail[1] + dy * along + ny * reach - height / 2
            cx = min(max(4.0, x), frame.width_px - width - 4.0)
            cy = min(max(4.0, y), frame.height_px - height - 4.0)
            hits = any(
                cx - 3 <= px <= cx + width + 3 and cy - 3 <= py <= cy + height + 3 for px, py in arrow
            ) or any(
                cx - AVOID_PX <= px <= cx + width + AVOID_PX and cy - AVOID_PX <= py <= cy + height + AVOID_PX
                for px, py in avoid
            )
            candidates.append((hits, abs(cx - x) + abs(cy - y) + extra, round(cx), round(cy)))
    _, _, x, y = min(candidates)
    return x, y


def _goal_off_map(
    image, frame: MapFrame, episode: Episode, result: PipelineResult, texts: list, avoid=()
) -> GoalMark:
    """The arrow towards a goal off the map and its distance; the label clear of the anchor and ``avoid``."""
    anchor, name = _anchor(frame, episode, result)
    x, y = float(result.world_pose[0]), float(result.world_pose[1])
    distance = math.hypot(x - anchor[0], y - anchor[1])
    tip = border_point(frame, anchor, (x, y))
    start = frame.to_pixel(*anchor)
    dx, dy = tip[0] + 0.5 - start[0], tip[1] + 0.5 - start[1]
    span = math.hypot(dx, dy)
    ux, uy = dx / span, dy / span
    length = min(OFF_MAP_ARROW_PX, span)
    tail = (round(tip[0] - ux * length), round(tip[1] - uy * length))
    _dashed(image, (round(start[0]), round(start[1])), tail, GOAL)  # the arrow itself: after the text
    label = f"goal {distance:.1f} m from {name}"
    texts.append(
        (_beside(tail, tip, label, frame, avoid=[start, *avoid]), label, 14, GOAL, True)
    )  # not over the anchor
    return GoalMark(False, tip, distance, name, label, tail)


def map_regions(
    episode: Episode, result: PipelineResult, label: LabelPose | None = None
) -> list[tuple[float, float, float]]:
    """The world discs ``(x, y, radius_m)`` the map must show: each view's base (``MIN_PADDING_M``
    round it) and the target (when lifted) with every base pose that reaches it round it: the arm's
    reach from the shoulder, plus the shoulder's offset and the footprint's half diagonal; with a
    ``label``, its pose and its target (``MIN_PADDING_M`` round each)."""
    regions = [(float(o.base_pose[0]), float(o.base_pose[1]), 0.0) for o in episode.observations]
    if _finite(result.target_world):
        robot = episode.robot_config
        shoulder = math.hypot(robot.arm.shoulder[0], robot.arm.shoulder[1])
        half_diagonal = math.hypot(robot.footprint_length, robot.footprint_width) / 2
        reach = robot.arm.max_reach + shoulder + half_diagonal
        regions.append((float(result.target_world[0]), float(result.target_world[1]), reach))
    if label is not None:
        regions.append((float(label.pose_world[0]), float(label.pose_world[1]), 0.0))
        if _finite(label.target_world):
            regions.append((float(label.target_world[0]), float(label.target_world[1]), 0.0))
    return regions


def draw_map(
    episode: Episode,
    result: PipelineResult,
    width_px: int,
    height_px: int,
    grid: OccupancyGrid | None = None,
    label: LabelPose | None = None,
) -> MapPanel:
    """The map of ``result`` on ``episode`` as a ``width_px`` x ``height_px`` RGB image.

    ``grid``: the obstacles to paint (default: those the episode's depth images see); ``label``:
    the benchmark's label pose and target, drawn in ``LABEL`` under the method's marks."""
    frame = map_frame_for(map_regions(episode, result, label), width_px, height_px)
    image = np.full((height_px, width_px, 3), BACKGROUND, dtype=np.uint8)
    texts: list = []
    _obstacles(image, frame, episode, grid)
    _grid_lines(image, frame, scale_bar_length_m(frame), texts)
    scale_bar = _scale_bar(image, frame, texts)
    _views(image, frame, episode, result.selected_view, texts)
    label_pixel = None if label is None else _label_pose(image, frame, episode, label)
    if _finite(result.target_world):
        target = _px(frame, *result.target_world[:2])
        cv2.drawMarker(image, target, TARGET, cv2.MARKER_STAR, 18, 2, cv2.LINE_AA)
    goal = None
    if _finite(result.world_pose) and frame.contains(*result.world_pose[:2]):
        goal = _goal_on_map(image, frame, episode, result.world_pose)
    cv2.rectangle(image, (0, 0), (width_px - 1, height_px - 1), BORDER, 1)
    if _finite(result.world_pose) and goal is None:
        goal = _goal_off_map(
            image, frame, episode, result, texts, [] if label_pixel is None else [label_pixel]
        )
    image = draw_texts(image, texts, halo=True)
    if goal is not None and not goal.on_map:  # last, so no label's halo covers its tip on the border
        _arrow(image, goal.arrow_tail, goal.pixel, GOAL, 3, 14)
    return MapPanel(image, frame, scale_bar, goal, label_pixel)

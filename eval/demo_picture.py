"""``unilm-nav demo``'s ``result.png``: a benchmark card per leg, on the layout ``unilm-nav run``'s
picture follows.

Why a sheet per leg and not a matplotlib figure: the demo's picture is the first one a new user sees,
and the old figure put the leg's caption over the bottom of the thumbnails, lost a goal off the map
and left landscape views a third of the sheet. Each leg here is planned by ``engine.result_layout``
(text in bands above and below the images, portrait views in a row and landscape views in a grid)
and drawn with ``engine.visualize``'s pieces: its views (the chosen one framed red with the method's
point, the label's best view with the label's point as a green ring) and ``gallery.leg_map`` (the
scene's true occupancy grid, a scale bar, the label pose and target, the goal always drawn: an
arrow clipped at the border with its distance when it lies off the map). A pick-and-place episode
stacks its two legs under one header with the episode's outcome. ``DemoPicture`` says where every
part went (sheet pixels), so tests read the picture itself. Same input, same bytes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from unilm_nav.engine.map_drawing import CHOSEN, MapPanel
from unilm_nav.engine.map_frame import metres_label, scale_bar_length_m
from unilm_nav.engine.picture_text import draw_texts, wrap
from unilm_nav.engine.result_layout import (
    CAPTION_LINE_HEIGHT,
    GAP,
    MARGIN,
    TITLE_LINE_HEIGHT,
    Box,
    SheetLayout,
    plan_sheet,
)
from unilm_nav.engine.visualize import (
    BLACK,
    CAPTION_SIZE,
    FAILED_RED,
    LABEL_SIZE,
    OK_GREEN,
    TITLE_SIZE,
    WARNING,
    draw_legend,
    legend_rows,
    paste_view,
)

from .gallery import label_point_on, leg_map, legend_entries, marked_view

HEADER_SIZE = 22  # px: the episode's header line
RULE_GREY = (200, 200, 200)


@dataclass(frozen=True)
class LegSheet:
    """One leg's part of the sheet: its ``layout`` (boxes relative to the leg, whose origin is sheet
    row ``top``), the ``map`` drawn at ``layout.map`` and the legend's texts."""

    top: int
    layout: SheetLayout
    map: MapPanel
    legend: tuple[str, ...]

    def on_sheet(self, box: Box) -> Box:
        """``box`` of this leg's layout in sheet pixels."""
        return replace(box, y=box.y + self.top)


@dataclass(frozen=True)
class DemoPicture:
    """``image`` (H x W x 3 uint8 RGB), the ``header`` band (episode and outcome) and the ``legs``."""

    image: np.ndarray
    header: Box
    legs: tuple[LegSheet, ...]

    @property
    def text_boxes(self) -> tuple[Box, ...]:
        """Every text band in sheet pixels: the header, and per leg its title, caption, labels, legend."""
        return (self.header, *(leg.on_sheet(box) for leg in self.legs for box in leg.layout.text_boxes))

    @property
    def image_boxes(self) -> tuple[Box, ...]:
        """Every view cell and map in sheet pixels."""
        return tuple(leg.on_sheet(box) for leg in self.legs for box in leg.layout.image_boxes)


def _outcome(record: dict) -> str:
    if record["success"]:
        return "SUCCESS"
    return f"FAILED at {record['failed_stage']}: {record['failure_reason']}"


def _yes_no(value) -> str:
    return "n/a" if value is None else ("yes" if value else "no")


def _pose(goal) -> str:
    if goal.pose_world is None:
        return "no goal pose"
    return "goal (x, y, θ) = ({:.2f}, {:.2f}, {:.2f})".format(*goal.pose_world)


def _leg_caption(leg, goal, leg_record: dict, width: int, alone: bool) -> list[tuple[str, tuple]]:
    """The leg's caption lines: instruction, outcome (a lone leg's failure is the header's, not
    repeated), the goal and what the method chose against the labels, and the pose check's problem."""
    instruction = " ".join(str(leg_record["instruction"] or "").split())  # a pick leg's may be empty
    lines = []
    if instruction:
        lines += [
            (line, BLACK) for line in wrap(f"instruction: {instruction}", CAPTION_SIZE, width, max_lines=2)
        ]
    status, colour = "", BLACK
    if leg_record["success"]:
        status, colour = f"success: executed and reached · {_pose(goal)}", OK_GREEN
    elif leg_record["failed_stage"] is None:  # a later leg after a failed one
        status, colour = leg_record["failure_reason"], WARNING
    elif not alone:
        status, colour = f"FAILED at {leg_record['failed_stage']}: {leg_record['failure_reason']}", FAILED_RED
    if status:
        lines += [(line, colour) for line in wrap(" ".join(status.split()), CAPTION_SIZE, width, max_lines=3)]
    diagnostics = leg_record["diagnostics"]
    best = leg.labels.view.best_view
    chosen = "no view chosen" if goal.view is None else f"view {goal.view} chosen"
    facts = [] if leg_record["success"] else [_pose(goal)]
    facts += [
        f"{chosen} (label's best: view {best})",
        f"point on the target: {_yes_no(diagnostics['affordance_hit'])}",
    ]
    if diagnostics.get("affordance_pixel_error") is not None:
        facts[-1] += f" ({diagnostics['affordance_pixel_error']:.0f} px from the label's)"
    feasible = f"pose feasible: {_yes_no(diagnostics['pose_feasible'])}"
    if not diagnostics["pose_feasible"] and diagnostics.get("pose_distance_to_feasible") is not None:
        feasible += f" ({diagnostics['pose_distance_to_feasible']:.2f} m from a feasible one)"
    facts.append(feasible)
    lines += [(line, BLACK) for line in wrap(" · ".join(facts), CAPTION_SIZE, width, max_lines=2)]
    if diagnostics.get("pose_problem"):
        problem = "pose check: " + " ".join(str(diagnostics["pose_problem"]).split())
        lines += [(line, WARNING) for line in wrap(problem, CAPTION_SIZE, width, max_lines=2)]
    return lines


def _plan_leg(leg, goal, leg_record: dict, number: int, count: int):
    """The leg's boxes, title, caption, map and legend rows, planned before anything is drawn."""
    first = leg.episode.observations[0].rgb
    k = leg.episode.num_views
    width = plan_sheet(k, first.shape[1], first.shape[0]).caption.width
    which = f"leg {number} of {count}: " if count > 1 else ""
    title = wrap(
        f"{which}{leg.kind} '{leg.object_name}' / '{leg.receptacle_name}'",
        TITLE_SIZE,
        width,
        bold=True,
        max_lines=1,
    )[0]
    caption = _leg_caption(leg, goal, leg_record, width, alone=count == 1)
    layout = plan_sheet(k, first.shape[1], first.shape[0], caption_lines=len(caption))
    panel = leg_map(leg, goal, layout.map.width, layout.map.height)  # band lines leave the map's size
    entries = legend_entries(goal, panel, any(label_point_on(leg, i) for i in range(k)))
    rows = legend_rows(entries, width)
    layout = plan_sheet(k, first.shape[1], first.shape[0], caption_lines=len(caption), legend_lines=len(rows))
    return layout, title, caption, panel, entries, rows


def _draw_leg(image: np.ndarray, top: int, leg, goal, planned) -> tuple[LegSheet, list]:
    """Paint the leg's views and map into ``image`` from row ``top``; return its record and texts."""
    layout, title, caption, panel, entries, rows = planned
    sheet = LegSheet(top, layout, panel, tuple(entry[2] for entry in entries))
    at = sheet.on_sheet
    texts: list = [((layout.title.x, at(layout.title).y + 3), title, TITLE_SIZE, BLACK, True)]
    for i, (line, colour) in enumerate(caption):
        texts.append(
            (
                (layout.caption.x, at(layout.caption).y + i * CAPTION_LINE_HEIGHT + 2),
                line,
                CAPTION_SIZE,
                colour,
                False,
            )
        )
    for i, (box, label) in enumerate(zip(layout.views, layout.view_labels)):
        chosen = i == goal.view
        paste_view(image, at(box), marked_view(leg, goal, i), chosen)
        name = f"view {i} (chosen)" if chosen else f"view {i}"
        if i == leg.labels.view.best_view:
            name = f"view {i} (chosen, label's)" if chosen else f"view {i} (label's)"
        texts.append(((label.x + 2, at(label).y + 3), name, LABEL_SIZE, CHOSEN if chosen else BLACK, chosen))
    box = at(layout.map)
    image[box.y : box.bottom, box.x : box.right] = panel.image
    grid = metres_label(scale_bar_length_m(panel.frame))
    map_name = wrap(
        f"true occupancy grid (x →, y ↑), grid {grid}", LABEL_SIZE, layout.map_label.width - 4, max_lines=1
    )
    texts.append(
        ((layout.map_label.x + 2, at(layout.map_label).y + 3), map_name[0], LABEL_SIZE, BLACK, False)
    )
    draw_legend(image, at(layout.legend), rows, texts)
    return sheet, texts


def render_demo(episode, goals, record: dict) -> DemoPicture:
    """The demo's picture of ``episode`` (an ``episodes.BenchmarkEpisode``), the method's ``goals`` (one
    per leg) and the demo's ``record`` (``result.json``'s content: the outcome per leg and overall)."""
    count = len(episode.legs)
    planned = [
        _plan_leg(leg, goal, leg_record, i + 1, count)
        for i, (leg, goal, leg_record) in enumerate(zip(episode.legs, goals, record["legs"]))
    ]
    width = max(plan[0].width for plan in planned)
    colour = OK_GREEN if record["success"] else FAILED_RED
    header_text = f"{record['key']} · {record['robot']} · {record['model']['method']}: {_outcome(record)}"
    header_lines = wrap(
        " ".join(header_text.split()), HEADER_SIZE, width - 2 * MARGIN, bold=True, max_lines=3
    )
    header = Box(MARGIN, MARGIN, width - 2 * MARGIN, len(header_lines) * TITLE_LINE_HEIGHT)
    tops, top = [], header.bottom + GAP - MARGIN  # each leg's layout starts with its own margin
    for layout, *_ in planned:
        tops.append(top)
        top += layout.height + GAP
    image = np.full((top - GAP, width, 3), 255, dtype=np.uint8)
    texts: list = [
        ((header.x, header.y + i * TITLE_LINE_HEIGHT + 3), line, HEADER_SIZE, colour, True)
        for i, line in enumerate(header_lines)
    ]
    legs = []
    for i, (leg, goal, plan) in enumerate(zip(episode.legs, goals, planned)):
        if i:  # a rule between two legs, in the gap above the second
            row = tops[i] - GAP // 2 - 1
            image[row, MARGIN : width - MARGIN] = RULE_GREY
        sheet, leg_texts = _draw_leg(image, tops[i], leg, goal, plan)
        legs.append(sheet)
        texts += leg_texts
    return DemoPicture(draw_texts(image, texts), header, tuple(legs))

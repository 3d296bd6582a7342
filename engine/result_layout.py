"""Where each part of ``result.png`` goes: pixel boxes for the title, caption, views, map and legend.

Why a layout of its own: the old picture put K views in one row of a fixed-height figure, so
landscape views (the B2-Z1's 640 x 480) filled a third of the sheet and the map's title, drawn
over the figure, ran into the thumbnails. Here every part gets a box in whole pixels before anything
is drawn: text lives in bands above and below the images (never over one), and the views' aspect
ratio chooses the grid: the one with the largest thumbnails on a sheet ``SHEET_WIDTH`` wide and at
most half as tall (a screen, or a figure across a two-column page). Portrait views (Stretch's
480 x 640) then go in one row, landscape views (the B2-Z1's 640 x 480) in two. The map is a square
as tall as the views' block, to their right. Pure arithmetic: no drawing, no I/O, so
tests assert on the boxes (``SheetLayout``) the picture was drawn into.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

SHEET_WIDTH = 1600  # px: the sheet's width; thumbnails are sized to fill it
MAX_SHEET_HEIGHT = SHEET_WIDTH // 2  # px: the sheet (with one caption line) is at most half as tall as wide
MARGIN = 12  # px around the sheet
GAP = 10  # px between parts
LABEL_HEIGHT = 24  # px: the strip above each thumbnail and the map that holds its name
TITLE_LINE_HEIGHT = 32  # px per title line
CAPTION_LINE_HEIGHT = 24  # px per caption line
LEGEND_LINE_HEIGHT = 28  # px per legend line


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in sheet pixels: columns ``x .. x + width - 1``, rows ``y .. y + height - 1``."""

    x: int
    y: int
    width: int
    height: int

    @property
    def right(self) -> int:
        """One past the last column."""
        return self.x + self.width

    @property
    def bottom(self) -> int:
        """One past the last row."""
        return self.y + self.height

    @property
    def area(self) -> int:
        return self.width * self.height

    def intersects(self, other: Box) -> bool:
        """Whether the two boxes share at least one pixel."""
        return (
            self.x < other.right and other.x < self.right and self.y < other.bottom and other.y < self.bottom
        )


@dataclass(frozen=True)
class SheetLayout:
    """The boxes one ``result.png`` was drawn into (sheet pixels, origin top-left).

    ``views[k]`` is view k's image cell (the thumbnail is fitted inside it), ``view_labels[k]`` the
    strip above it with its name; ``map`` the square map, ``map_label`` its strip; ``title`` and
    ``caption`` the bands above the images, ``legend`` the band below them."""

    width: int
    height: int
    rows: int
    columns: int
    title: Box
    caption: Box
    views: tuple[Box, ...]
    view_labels: tuple[Box, ...]
    map: Box
    map_label: Box
    legend: Box

    @property
    def text_boxes(self) -> tuple[Box, ...]:
        return (self.title, self.caption, self.legend, *self.view_labels, self.map_label)

    @property
    def image_boxes(self) -> tuple[Box, ...]:
        return (*self.views, self.map)

    def image_fraction(self) -> float:
        """The share of the sheet's pixels that the views and the map cover (0..1)."""
        return sum(box.area for box in self.image_boxes) / (self.width * self.height)


@dataclass(frozen=True)
class _Grid:
    rows: int
    columns: int
    thumb_width: int
    thumb_height: int

    @property
    def block_height(self) -> int:
        """Height of the views' block (labels included), which is also the map column's."""
        return self.rows * (LABEL_HEIGHT + self.thumb_height) + (self.rows - 1) * GAP

    @property
    def map_side(self) -> int:
        return self.block_height - LABEL_HEIGHT


def _grid(rows: int, num_views: int, aspect: float) -> _Grid:
    """The thumbnails' size for ``rows`` rows when the views and the square map fill ``SHEET_WIDTH``."""
    columns = math.ceil(num_views / rows)
    # SHEET_WIDTH = 2 MARGIN + columns (w + GAP) + map_side, map_side = rows a w + (rows - 1)(LABEL + GAP)
    free = SHEET_WIDTH - 2 * MARGIN - columns * GAP - (rows - 1) * (LABEL_HEIGHT + GAP)
    width = max(16, math.floor(free / (columns + rows * aspect)))
    return _Grid(rows, columns, width, max(16, round(width * aspect)))


def _shrunk(grid: _Grid, aspect: float, block_limit: int) -> _Grid:
    """``grid`` with thumbnails small enough that its block is at most ``block_limit`` px tall."""
    height = max(16, (block_limit - (grid.rows - 1) * GAP) // grid.rows - LABEL_HEIGHT)
    return _Grid(grid.rows, grid.columns, max(16, math.floor(height / aspect)), height)


def choose_grid(num_views: int, view_width: int, view_height: int) -> _Grid:
    """Rows and thumbnail size: the largest thumbnails whose sheet (one caption line) fits
    ``SHEET_WIDTH`` x ``MAX_SHEET_HEIGHT``; ties go to fewer rows.

    Portrait views fill the width in one row long before a second row fits under the height;
    landscape views are half as tall, so two rows do. When no grid fits (one or two views, whose
    thumbnails would be huge), the flattest one is shrunk to fit, and the sheet is narrower."""
    aspect = view_height / view_width
    fixed = 2 * MARGIN + TITLE_LINE_HEIGHT + CAPTION_LINE_HEIGHT + LEGEND_LINE_HEIGHT + 2 * GAP
    candidates = [
        _grid(rows, num_views, aspect)
        for rows in range(1, num_views + 1)
        if math.ceil(num_views / math.ceil(num_views / rows)) == rows  # no empty row
    ]
    fitting = [g for g in candidates if g.block_height + fixed <= MAX_SHEET_HEIGHT]
    if fitting:
        return max(fitting, key=lambda g: (g.thumb_width * g.thumb_height, -g.rows))
    flattest = min(candidates, key=lambda g: (g.block_height, g.rows))
    return _shrunk(flattest, aspect, MAX_SHEET_HEIGHT - fixed)


def plan_sheet(
    num_views: int,
    view_width: int,
    view_height: int,
    title_lines: int = 1,
    caption_lines: int = 1,
    legend_lines: int = 1,
) -> SheetLayout:
    """The boxes of a sheet for ``num_views`` views of ``view_width`` x ``view_height`` px.

    The bands' heights come from their line counts; the grid and the sheet's width do not depend
    on them, so a caller plans once with one line each, wraps its text to ``caption.width`` and
    plans again with the counts. The last row of views, when not full, is centred under the others."""
    if num_views < 1 or view_width < 1 or view_height < 1:
        raise ValueError(
            f"plan_sheet: need at least one view of positive size, got {num_views} views "
            f"of {view_width} x {view_height} px"
        )
    grid = choose_grid(num_views, view_width, view_height)
    cell_w, cell_h = grid.thumb_width, grid.thumb_height
    views_width = grid.columns * cell_w + (grid.columns - 1) * GAP
    width = 2 * MARGIN + views_width + GAP + grid.map_side
    inner = width - 2 * MARGIN
    title = Box(MARGIN, MARGIN, inner, title_lines * TITLE_LINE_HEIGHT)
    caption = Box(MARGIN, title.bottom, inner, caption_lines * CAPTION_LINE_HEIGHT)
    top = caption.bottom + GAP
    views, labels = [], []
    for k in range(num_views):
        row, column = divmod(k, grid.columns)
        in_row = min(grid.columns, num_views - row * grid.columns)
        indent = (grid.columns - in_row) * (cell_w + GAP) // 2
        x = MARGIN + indent + column * (cell_w + GAP)
        y = top + row * (LABEL_HEIGHT + cell_h + GAP)
        labels.append(Box(x, y, cell_w, LABEL_HEIGHT))
        views.append(Box(x, y + LABEL_HEIGHT, cell_w, cell_h))
    map_x = MARGIN + views_width + GAP
    map_label = Box(map_x, top, grid.map_side, LABEL_HEIGHT)
    map_box = Box(map_x, top + LABEL_HEIGHT, grid.map_side, grid.map_side)
    legend = Box(MARGIN, top + grid.block_height + GAP, inner, legend_lines * LEGEND_LINE_HEIGHT)
    return SheetLayout(
        width=width,
        height=legend.bottom + MARGIN,
        rows=grid.rows,
        columns=grid.columns,
        title=title,
        caption=caption,
        views=tuple(views),
        view_labels=tuple(labels),
        map=map_box,
        map_label=map_label,
        legend=legend,
    )

"""``result.png`` read back as pixels: text never over an image, the sheet filled for portrait and
landscape views, a true scale bar, the goal drawn even off the map, and the same bytes every time.

The results come from the real pipeline (replay backend) on synthetic episodes: Stretch's camera is
480 x 640 (portrait), the B2-Z1's 640 x 480 (landscape).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from PIL import Image
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.engine.episode import save_episode
from unilm_nav.engine.map_drawing import GOAL, SCALE, SCALE_BAR_HEIGHT_PX
from unilm_nav.engine.map_frame import ROUND_LENGTHS_M, MapFrame, border_point, map_frame_for
from unilm_nav.engine.picture_text import text_width, wrap
from unilm_nav.engine.pipeline import Pipeline
from unilm_nav.engine.pipeline_config import get_preset
from unilm_nav.engine.result_layout import MAX_SHEET_HEIGHT, SHEET_WIDTH, plan_sheet
from unilm_nav.engine.run_command import RunConfig, run
from unilm_nav.engine.synthetic_episode import make_episode
from unilm_nav.engine.visualize import draw_result, draw_view_panel, render_result

ANSWERS = [
    ("view_selection", '{"ID": 3}'),
    ("affordance", '[{"point_2d": [250, 750], "label": "cup"}]'),
    ("base_pose", json.dumps({"x": 0.5, "y": 0.8, "theta": 0.3, "arm_reach": 0.4, "arm_lift": 0.9})),
]
ROBOTS = {"portrait": "stretch", "landscape": "b2z1"}
LONG_FAILURE = "the answer was not a pose: " + "no number where x should be, " * 12


def _answers(path, lines=ANSWERS):
    rows = [{"_meta": {"grammar": "qwen3-vl"}}] + [{"stage": s, "text": t} for s, t in lines]
    path.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """``{"portrait" | "landscape": (episode, result)}``: a successful pipeline run on each camera."""
    out = {}
    for shape, robot in ROBOTS.items():
        episode = make_episode(robot, "place")
        answers = _answers(tmp_path_factory.mktemp(shape) / "answers.jsonl")
        backend = create_backend("replay", BackendConfig(answers=str(answers)))
        result = Pipeline(backend, get_preset("default")).run(episode)
        assert result.ok, result.failure
        out[shape] = (episode, result)
    return out


def _sheet_pixel(picture, column: int, row: int) -> tuple[int, ...]:
    box = picture.layout.map
    return tuple(int(v) for v in picture.image[box.y + row, box.x + column])


def _failed(result):
    return dataclasses.replace(result, status="failed", failed_stage="base_pose", failure=LONG_FAILURE)


@pytest.mark.parametrize("shape", ROBOTS)
@pytest.mark.parametrize("outcome", ["ok", "failed"])
def test_text_bands_are_clear_of_every_image(runs, shape, outcome):
    episode, result = runs[shape]
    if outcome == "failed":
        result = _failed(result)
    picture = render_result(episode, result, note="a note from the caller")
    layout = picture.layout
    assert picture.image.shape == (layout.height, layout.width, 3)
    for text in layout.text_boxes:
        for image in layout.image_boxes:
            assert not text.intersects(image), (text, image)
    boxes = layout.image_boxes + layout.text_boxes
    for i, a in enumerate(boxes):
        assert 0 <= a.x and a.right <= layout.width and 0 <= a.y and a.bottom <= layout.height, a
        assert not any(a.intersects(b) for b in boxes[i + 1 :]), a
    if outcome == "failed":  # the whole reason wraps into the caption band, which grows for it
        assert layout.caption.height >= 4 * 24
    caption = picture.image[layout.caption.y : layout.caption.bottom, layout.caption.x : layout.caption.right]
    assert (caption < 250).any()  # the caption was written in its band
    first_image_row = min(box.y for box in layout.view_labels)
    gap = picture.image[layout.caption.bottom : first_image_row]
    assert gap.size and (gap == 255).all()  # and nothing of it spilled towards the images


def test_portrait_views_go_in_a_row_and_landscape_in_a_grid_that_fills_the_sheet(runs):
    portrait = render_result(*runs["portrait"]).layout
    landscape = render_result(*runs["landscape"]).layout
    assert (portrait.rows, portrait.columns) == (1, 5)
    assert (landscape.rows, landscape.columns) == (2, 3)
    for layout in (portrait, landscape):
        assert layout.image_fraction() > 0.55, layout
        assert layout.width <= SHEET_WIDTH and layout.height <= MAX_SHEET_HEIGHT
    # the old sheet: 1395 x 576 for either, the landscape views 150 px wide in one row
    assert landscape.views[0].width >= 300 and portrait.views[0].height >= 300


@pytest.mark.parametrize("num_views", range(1, 11))
@pytest.mark.parametrize("size", [(480, 640), (640, 480), (640, 640), (1280, 720)])
def test_every_grid_fills_half_the_sheet_and_keeps_boxes_apart(num_views, size):
    layout = plan_sheet(num_views, *size)
    assert layout.image_fraction() > 0.5, (layout.rows, layout.columns)
    assert layout.height <= MAX_SHEET_HEIGHT and layout.width <= SHEET_WIDTH
    boxes = layout.image_boxes + layout.text_boxes
    assert not any(a.intersects(b) for i, a in enumerate(boxes) for b in boxes[i + 1 :])


@pytest.mark.parametrize("shape", ROBOTS)
def test_the_scale_bar_is_its_length_times_the_maps_scale(runs, shape):
    picture = render_result(*runs[shape])
    bar, frame = picture.map.scale_bar, picture.map.frame
    assert bar.length_m in ROUND_LENGTHS_M
    assert bar.length_px == round(bar.length_m * frame.px_per_m)
    assert 0.05 * frame.width_px <= bar.length_px <= 0.3 * frame.width_px
    for row in range(bar.top, bar.top + SCALE_BAR_HEIGHT_PX):
        line = [
            _sheet_pixel(picture, column, row) for column in range(bar.left - 3, bar.left + bar.length_px + 3)
        ]
        black = [i for i, pixel in enumerate(line) if pixel == SCALE]
        assert black == list(range(3, 3 + bar.length_px)), row  # one run, exactly length_px long
    label = picture.image[
        picture.layout.map.y + bar.top - 20 : picture.layout.map.y + bar.top - 2,
        picture.layout.map.x + bar.left : picture.layout.map.x + bar.left + bar.length_px,
    ]
    assert (label < 100).any()  # its label ("1 m") above it


@pytest.mark.parametrize("shape", ROBOTS)
@pytest.mark.parametrize("direction_deg", [0, 90, 180, 270, 30, 135, 225, 300])
def test_a_goal_off_the_map_is_an_arrow_at_the_border_with_its_distance(runs, shape, direction_deg):
    episode, result = runs[shape]
    tx, ty, _ = result.target_world
    angle = math.radians(direction_deg)
    goal = (tx + 12.0 * math.cos(angle), ty + 12.0 * math.sin(angle), 0.0)
    picture = render_result(episode, dataclasses.replace(result, world_pose=goal))
    mark, frame = picture.map.goal, picture.map.frame
    assert not frame.contains(*goal[:2]) and mark is not None and not mark.on_map
    column, row = mark.pixel
    assert column in (0, frame.width_px - 1) or row in (0, frame.height_px - 1), mark.pixel
    assert _sheet_pixel(picture, column, row) == GOAL
    start = frame.to_pixel(tx, ty)
    drawn = math.atan2(-(row + 0.5 - start[1]), column + 0.5 - start[0])  # rows grow downwards
    assert abs(math.remainder(drawn - angle, 2 * math.pi)) < math.radians(2)
    assert mark.anchor == "target" and mark.distance_m == pytest.approx(12.0)
    assert mark.label == "goal 12.0 m from target"
    assert any("goal off the map" in text for text in picture.legend)


@pytest.mark.parametrize("shape", ROBOTS)
def test_a_goal_on_the_map_is_drawn_where_it_is(runs, shape):
    episode, result = runs[shape]
    picture = render_result(episode, result)
    mark, frame = picture.map.goal, picture.map.frame
    assert frame.contains(*result.world_pose[:2]) and mark.on_map
    expected = frame.to_pixel(*result.world_pose[:2])
    assert mark.pixel == (math.floor(expected[0]), math.floor(expected[1]))
    column, row = mark.pixel
    patch = picture.image[
        picture.layout.map.y + row - 20 : picture.layout.map.y + row + 21,
        picture.layout.map.x + column - 20 : picture.layout.map.x + column + 21,
    ]
    assert (patch == GOAL).all(axis=2).sum() > 20  # heading arrow and footprint in the goal's blue
    assert {"chosen view", "target", "goal footprint", "goal heading", "obstacles (depth)"} <= set(
        picture.legend
    )
    assert not any("off the map" in text for text in picture.legend)


def test_a_run_that_failed_before_any_pose_still_draws(tmp_path):
    episode = make_episode("b2z1", "pick")
    answers = _answers(tmp_path / "answers.jsonl", [("view_selection", "no idea")] * 4)
    result = Pipeline(
        create_backend("replay", BackendConfig(answers=str(answers))), get_preset("default")
    ).run(episode)
    assert not result.ok and result.world_pose is None
    picture = render_result(episode, result)
    assert picture.map.goal is None and picture.layout.image_fraction() > 0.5
    assert picture.legend == ("base pose of view k", "obstacles (depth)")  # only what the map shows


def test_same_input_same_bytes(runs, tmp_path):
    episode, result = runs["landscape"]
    a = draw_result(episode, result, tmp_path / "a.png").read_bytes()
    b = draw_result(episode, result, tmp_path / "b.png").read_bytes()
    c = draw_result(episode, result, tmp_path / "c.png", note="another note").read_bytes()
    assert a == b and a != c


def test_unilm_nav_run_writes_this_picture(tmp_path):
    save_episode(make_episode("stretch", "pick"), tmp_path / "episode")
    answers = _answers(tmp_path / "answers.jsonl")
    cfg = RunConfig(
        episode_dir=str(tmp_path / "episode"),
        backend="replay",
        answers=str(answers),
        out=str(tmp_path / "out"),
    )
    result = run(dataclasses.replace(cfg, quiet=True))
    with Image.open(tmp_path / "out" / "result.png") as written:
        pixels = np.asarray(written.convert("RGB"))
    from unilm_nav.engine.episode import load_episode

    assert (pixels == render_result(load_episode(tmp_path / "episode"), result).image).all()


@pytest.mark.parametrize(
    ("inside", "outside"),
    [
        ((0.0, 0.0), (10.0, 0.0)),
        ((0.0, 0.0), (0.0, -10.0)),
        ((0.3, -0.2), (-4.0, 7.0)),
        ((1.0, 1.0), (5.0, 5.0)),
    ],
)
def test_border_point_is_on_the_border_and_on_the_segment(inside, outside):
    frame = map_frame_for([(0.0, 0.0, 1.0)], 200, 150)
    column, row = border_point(frame, inside, outside)
    assert column in (0, 199) or row in (0, 149)
    c0, r0 = frame.to_pixel(*inside)
    c1, r1 = frame.to_pixel(*outside)
    # distance from the pixel centre to the line through the two points, in pixels
    distance = abs((c1 - c0) * (r0 - row - 0.5) - (r1 - r0) * (c0 - column - 0.5)) / math.hypot(
        c1 - c0, r1 - r0
    )
    assert distance < 1.0


def test_the_map_frame_holds_every_region_at_one_scale():
    regions = [(1.0, 0.5, 0.0), (1.8, 0.5, 0.0), (2.5, -1.5, 1.2)]
    frame = map_frame_for(regions, 320, 320)
    assert isinstance(frame, MapFrame)
    for x, y, r in regions:
        r = max(0.5, r)
        assert frame.x_min <= x - r and x + r <= frame.x_max + 1e-9
        assert frame.y_min <= y - r + 1e-9 and y + r <= frame.y_max + 1e-9
    assert frame.to_pixel(frame.x_min, frame.y_max) == (0.0, 0.0)


def test_wrap_keeps_lines_inside_the_width_and_marks_what_it_cut():
    lines = wrap(LONG_FAILURE, 16, 400)
    assert len(lines) > 3 and all(text_width(line, 16) <= 400 for line in lines)
    assert " ".join(lines).split() == LONG_FAILURE.split()
    cut = wrap(LONG_FAILURE, 16, 400, max_lines=2)
    assert len(cut) == 2 and cut[-1].endswith("…") and text_width(cut[-1], 16) <= 400
    assert wrap("x" * 300, 16, 100) and all(text_width(line, 16) <= 100 for line in wrap("x" * 300, 16, 100))


def test_draw_view_panel_still_draws_on_a_matplotlib_axis():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    episode = make_episode("stretch", "pick", num_views=1)
    fig, ax = plt.subplots()
    draw_view_panel(ax, episode.observations[0].rgb, 0, True, (100.0, 200.0), "view 0")
    assert ax.get_title() == "view 0 (chosen)" and len(ax.images) == 1
    plt.close(fig)

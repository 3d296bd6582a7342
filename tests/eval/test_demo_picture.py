"""``unilm-nav demo``'s ``result.png`` and eval's failure cards read back as pixels, on real smoke
episodes through the demo's own path (no model: the oracle and random baselines): text never over
an image, views laid out for their aspect ratio, a true scale bar, a goal off the map still drawn
at the border with its distance, both legs of a pick-and-place episode, the same bytes for the same
input, and the failure gallery still written from the new cards.

Stretch's camera is portrait (``smoke/3``, pick and place, the oracle), the B2-Z1's landscape
(``smoke/4``, pick, the random baseline: a failure with a long reason in the caption).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from PIL import Image
from unilm_nav.engine.map_drawing import GOAL, LABEL, SCALE, SCALE_BAR_HEIGHT_PX, TARGET
from unilm_nav.engine.map_frame import ROUND_LENGTHS_M
from unilm_nav.engine.result_layout import TITLE_LINE_HEIGHT
from unilm_nav.engine.visualize import FAILED_RED
from unilm_nav.eval.demo import DemoConfig, _record, run
from unilm_nav.eval.demo_picture import render_demo

IMAGE_SCALE = 0.5  # the half-resolution camera of the other benchmark tests
CASES = {"stretch_pick_and_place": (3, "oracle"), "b2z1_pick": (4, "random")}


def _inputs(episode_index: int, baseline: str):
    """``(episode, goals, record)`` exactly as ``demo.run`` builds them before drawing."""
    from unilm_nav.eval.episodes import EpisodeSettings, regenerate
    from unilm_nav.eval.methods import create_method
    from unilm_nav.eval.scoring import score_episode

    cfg = DemoConfig(baseline=baseline, episode=episode_index, image_scale=IMAGE_SCALE, quiet=True)
    method_cfg = cfg.method_config()
    settings = EpisodeSettings(image_scale=IMAGE_SCALE)
    method = create_method(method_cfg, settings)
    episode = regenerate(cfg.spec, settings)
    goals = method.goals(list(episode.legs))
    method.close()
    outcome = score_episode(episode, goals, method_cfg.name)
    return episode, goals, _record(cfg, method_cfg, None, episode, goals, outcome, {})


@pytest.fixture(scope="module")
def demos():
    """``{case: (episode, goals, record)}`` for each of ``CASES``."""
    return {name: _inputs(*case) for name, case in CASES.items()}


def _map_pixel(picture, leg: int, column: int, row: int) -> tuple[int, ...]:
    sheet = picture.legs[leg]
    box = sheet.on_sheet(sheet.layout.map)
    return tuple(int(v) for v in picture.image[box.y + row, box.x + column])


def _map_patch(picture, leg: int, column: int, row: int, half: int) -> np.ndarray:
    box = picture.legs[leg].on_sheet(picture.legs[leg].layout.map)
    return picture.image[
        box.y + row - half : box.y + row + half + 1, box.x + column - half : box.x + column + half + 1
    ]


@pytest.mark.parametrize("case", CASES)
def test_text_bands_are_clear_of_every_image(demos, case):
    picture = render_demo(*demos[case])
    height, width = picture.image.shape[:2]
    texts, images = picture.text_boxes, picture.image_boxes
    assert len(images) == sum(leg.episode.num_views + 1 for leg in demos[case][0].legs)
    for text in texts:
        for image in images:
            assert not text.intersects(image), (text, image)
    boxes = texts + images
    for i, a in enumerate(boxes):
        assert 0 <= a.x and a.right <= width and 0 <= a.y and a.bottom <= height, a
        assert not any(a.intersects(b) for b in boxes[i + 1 :]), a
    for sheet in picture.legs:
        caption = sheet.on_sheet(sheet.layout.caption)
        assert (picture.image[caption.y : caption.bottom, caption.x : caption.right] < 250).any()  # written
        first_label = min(sheet.on_sheet(box).y for box in sheet.layout.view_labels)
        gap = picture.image[caption.bottom : first_label]
        assert gap.size and (gap == 255).all()  # and nothing of it ran down towards the thumbnails
    if case == "b2z1_pick":  # the failure's long reason wraps in the header band, which grows for it
        assert picture.header.height >= 2 * TITLE_LINE_HEIGHT
        header = picture.image[
            picture.header.y : picture.header.bottom, picture.header.x : picture.header.right
        ]
        assert ((header == FAILED_RED).all(axis=2).sum(axis=1) > 0).sum() > TITLE_LINE_HEIGHT


def test_portrait_views_go_in_a_row_and_landscape_views_in_a_grid(demos):
    portrait = render_demo(*demos["stretch_pick_and_place"]).legs
    landscape = render_demo(*demos["b2z1_pick"]).legs
    assert [(s.layout.rows, s.layout.columns) for s in portrait] == [(1, 5), (1, 5)]
    assert [(s.layout.rows, s.layout.columns) for s in landscape] == [(2, 3)]
    for sheet in (*portrait, *landscape):
        assert sheet.layout.image_fraction() > 0.5, sheet.layout
    # the old figure drew the landscape views 200 px wide in one row, the map card below them
    assert landscape[0].layout.views[0].width >= 300 and portrait[0].layout.views[0].height >= 300


@pytest.mark.parametrize("case", CASES)
def test_each_maps_scale_bar_is_its_length_times_the_maps_scale(demos, case):
    picture = render_demo(*demos[case])
    for leg, sheet in enumerate(picture.legs):
        bar, frame = sheet.map.scale_bar, sheet.map.frame
        assert bar.length_m in ROUND_LENGTHS_M
        assert bar.length_px == round(bar.length_m * frame.px_per_m)
        for row in range(bar.top, bar.top + SCALE_BAR_HEIGHT_PX):
            line = [
                _map_pixel(picture, leg, column, row)
                for column in range(bar.left - 3, bar.left + bar.length_px + 3)
            ]
            assert [i for i, pixel in enumerate(line) if pixel == SCALE] == list(range(3, 3 + bar.length_px))


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("direction_deg", [0, 90, 200, 300])
def test_a_goal_off_the_map_is_an_arrow_at_the_border_and_the_label_pose_stays(demos, case, direction_deg):
    episode, goals, record = demos[case]
    goal = goals[0]
    tx, ty, _ = goal.target_world
    angle = math.radians(direction_deg)
    far = dataclasses.replace(
        goal, pose_world=(tx + 12.0 * math.cos(angle), ty + 12.0 * math.sin(angle), 0.0)
    )
    picture = render_demo(episode, [far, *goals[1:]], record)
    panel = picture.legs[0].map
    mark, frame = panel.goal, panel.frame
    assert not frame.contains(*far.pose_world[:2]) and mark is not None and not mark.on_map
    column, row = mark.pixel
    assert column in (0, frame.width_px - 1) or row in (0, frame.height_px - 1), mark.pixel
    assert _map_pixel(picture, 0, column, row) == GOAL  # the arrow's tip, on the border
    start = frame.to_pixel(tx, ty)
    drawn = math.atan2(-(row + 0.5 - start[1]), column + 0.5 - start[0])  # rows grow downwards
    assert abs(math.remainder(drawn - angle, 2 * math.pi)) < math.radians(2)
    assert mark.label == "goal 12.0 m from target"
    star = _map_patch(picture, 0, *(math.floor(v) for v in start), half=9)
    assert (star == TARGET).all(
        axis=2
    ).sum() >= 12  # the distance's label keeps off the target it counts from
    assert "goal off the map: arrow towards it" in picture.legs[0].legend
    # the benchmark's own answer is still on the map: the label pose, in the label's green
    label = episode.legs[0].labels.base_pose.pose_world
    assert frame.contains(*label[:2]) and panel.label is not None
    patch = _map_patch(picture, 0, *panel.label, half=12)
    assert (patch == LABEL).all(axis=2).sum() > 20
    assert {"label pose", "label target", "obstacles (true grid)"} <= set(picture.legs[0].legend)


def test_a_pick_and_place_episode_draws_both_legs_under_one_header(demos):
    episode, goals, record = demos["stretch_pick_and_place"]
    assert record["success"] and [leg["kind"] for leg in record["legs"]] == ["pick", "place"]
    picture = render_demo(episode, goals, record)
    first, second = picture.legs
    assert picture.header.bottom <= first.on_sheet(first.layout.title).y
    assert first.on_sheet(first.layout.legend).bottom < second.on_sheet(second.layout.title).y
    assert second.top + second.layout.height == picture.image.shape[0]
    for sheet, leg, goal in zip(picture.legs, episode.legs, goals):
        mark = sheet.map.goal
        assert mark is not None and mark.on_map  # the oracle's goal is the label pose: on the map
        expected = sheet.map.frame.to_pixel(*goal.pose_world[:2])
        assert mark.pixel == (math.floor(expected[0]), math.floor(expected[1]))
        assert sheet.map.label is not None
        assert {"goal pose", "label pose", "method's point", "label's point"} <= set(sheet.legend)
    assert first.map.frame != second.map.frame  # each leg on its own map (its own views and target)


def test_the_demo_writes_this_picture_with_the_same_bytes_every_time(demos, tmp_path):
    index, baseline = CASES["b2z1_pick"]
    written = []
    for name in ("a", "b"):
        cfg = DemoConfig(baseline=baseline, episode=index, image_scale=IMAGE_SCALE, out=str(tmp_path / name))
        result = run(dataclasses.replace(cfg, quiet=True))
        written.append(result.result_png.read_bytes())
    assert written[0] == written[1]
    with Image.open(tmp_path / "a" / "result.png") as image:
        pixels = np.asarray(image.convert("RGB"))
    assert (pixels == render_demo(*demos["b2z1_pick"]).image).all()
    assert not list((tmp_path / "a").glob("*.tmp"))


def test_the_failure_gallery_is_still_written_from_the_new_cards(demos, tmp_path):
    from unilm_nav.eval.episodes import EpisodeSettings
    from unilm_nav.eval.gallery import card_name, render_card
    from unilm_nav.eval.methods import MethodConfig
    from unilm_nav.eval.runner import EvalConfig
    from unilm_nav.eval.runner import run as run_eval

    cfg = EvalConfig(
        method=MethodConfig(baseline="random"),
        out=str(tmp_path / "random"),
        split="smoke",
        episodes=2,  # smoke/0 (Stretch pick) and smoke/4 (B2-Z1 pick)
        settings=EpisodeSettings(image_scale=IMAGE_SCALE),
        progress=False,
    )
    metrics = run_eval(cfg)
    assert metrics["success_rates"]["all"] == 0.0
    out = tmp_path / "random"
    assert (out / "failure_gallery.png").exists()
    episode, goals, _ = demos["b2z1_pick"]
    with Image.open(out / "cards" / card_name(episode.spec.key)) as image:
        pixels = np.asarray(image.convert("RGB"))
    card = render_card(episode.legs[0], goals[0])
    assert (pixels == card.image).all()  # the runner's card is the new one
    assert not card.view.intersects(card.map) and not card.legend.intersects(card.map)
    bar = card.panel.scale_bar
    assert bar.length_px == round(bar.length_m * card.panel.frame.px_per_m)
    row = pixels[card.map.y + bar.top, card.map.x : card.map.right]
    assert ((row == SCALE).all(axis=1)).sum() == bar.length_px

"""The embedded model's pointer head read by its backend plug-in (``transformers-pointer``) and handed
to the pipeline as a value (``Generation.reading``)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.engine.backends.base import BackendError
from unilm_nav.engine.backends.pointer_readout import (
    WINDOW,
    PointerHead,
    attention_point,
    first_coordinate_digit,
    image_token_spans,
    pointer_head_in,
    pointer_head_of,
    view_choice,
)
from unilm_nav.engine.formats import get_format
from unilm_nav.engine.formats.types import ImageGeometry
from unilm_nav.engine.types import Request, SamplingParams


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 12), st.integers(1, 12), st.data(), st.floats(16, 640), st.floats(16, 640))
def test_the_point_lies_in_the_image_and_near_the_most_attended_cell(rows, cols, data, width, height):
    weights = data.draw(arrays(np.float64, rows * cols, elements=st.floats(0, 1)))
    u, v = attention_point(weights, rows, cols, width, height)
    assert 0 <= u <= width and 0 <= v <= height
    row, col = divmod(int(np.argmax(weights)), cols)
    # the centre stays inside the window of cells around the most-attended one
    assert (col - WINDOW) * width / cols - 1e-6 <= u <= (col + WINDOW + 1) * width / cols + 1e-6
    assert (row - WINDOW) * height / rows - 1e-6 <= v <= (row + WINDOW + 1) * height / rows + 1e-6


def test_one_hot_attention_gives_that_cells_centre_and_a_neighbour_pulls_towards_itself():
    weights = np.zeros(12)
    weights[5] = 1.0  # row 1, col 1 of a 3 x 4 grid
    assert attention_point(weights, 3, 4, 400, 300) == pytest.approx((150.0, 150.0))
    weights[6] = 1.0  # the cell to the right, equally attended: the centre moves halfway to it
    assert attention_point(weights, 3, 4, 400, 300) == pytest.approx((200.0, 150.0))
    weights[0] = 5.0  # cell 0 becomes the most attended; its window holds cell 5, which pulls the centre in
    u, v = attention_point(weights, 3, 4, 400, 300)
    assert u < 150 and v < 150


def test_first_coordinate_digit_skips_the_digit_of_point_2d(tiny_qwen3_vl):
    from transformers import AutoTokenizer

    tokenizer = AutoTokenizer.from_pretrained(tiny_qwen3_vl, local_files_only=True)
    text = '[{"point_2d": [407, 52], "label": "cup"}]'
    tokens = tokenizer.encode(text, add_special_tokens=False)
    decode = tokenizer.decode
    index = first_coordinate_digit(tokens, tokenizer.encode("\n", add_special_tokens=False)[-1], decode)
    assert index is not None
    assert decode(tokens[index:]).startswith("4"), decode(tokens[index:])
    assert (
        first_coordinate_digit(tokenizer.encode('{"view": "none"}', add_special_tokens=False), 0, decode)
        is None
    )


def test_the_read_point_replaces_the_answers_first_point_inside_the_image_and_keeps_the_rest():
    import dataclasses

    from unilm_nav.engine.formats.types import PixelBox
    from unilm_nav.engine.pipeline import _read_point
    from unilm_nav.engine.types import Generation, Reading

    fmt = get_format("qwen3-vl")
    geometry = ImageGeometry(width=240, height=320)
    answer = fmt.parse('[{"point_2d": [552, 27], "label": "yellow apple"}, {"point_2d": [10, 10]}]', geometry)
    read = _read_point(answer, Generation("", 0, 0, reading=Reading(point=(120.0, 80.0))), geometry)
    assert read.labels == answer.labels and read.points[1:] == answer.points[1:]
    assert (read.points[0].u, read.points[0].v) == (120.0, 80.0)  # the value itself: no text, no rounding
    clamped = _read_point(
        answer, Generation("", 0, 0, reading=Reading(point=(500.0, -3.0))), geometry
    ).points[0]
    assert (clamped.u, clamped.v) == (240.0, 0.0)
    assert _read_point(answer, Generation("", 0, 0), geometry) is answer  # a plain backend: its own answer
    boxed = dataclasses.replace(answer, points=(), boxes=(PixelBox(10, 20, 30, 40),), labels=("",))
    assert (
        _read_point(boxed, Generation("", 0, 0, reading=Reading(point=(1.0, 1.0))), geometry) is boxed
    )  # no point


def test_the_pointer_head_comes_from_unilm_nav_json_or_the_tune_record(tmp_path):
    record = {"tune": {"pointer": {"weight": 1.0, "layer": -2, "head": 3}}}
    assert pointer_head_of({}, record) == PointerHead(-2, 3)
    assert pointer_head_of({}, {"tune": {"pointer": {"weight": 0.0, "layer": -2, "head": 3}}}) is None
    assert pointer_head_of({}, None) is None
    # a run of today's kit names the head in its record's model_metadata (lab's PointerLoss)
    assert pointer_head_of({}, {"model_metadata": {"pointer_head": {"layer": -1, "head": 2}}}) == PointerHead(
        -1, 2
    )
    assert pointer_head_of({"pointer_head": {"layer": 1, "head": 0}}, record) == PointerHead(1, 0)
    (tmp_path / "tune_config.json").write_text(json.dumps(record))
    assert pointer_head_in(tmp_path) == PointerHead(-2, 3)
    (tmp_path / "unilm_nav.json").write_text("{broken")
    with pytest.raises(ValueError, match="unilm_nav.json"):
        pointer_head_in(tmp_path)


def test_a_checkpoint_without_a_pointer_head_is_refused_by_both_pointer_backends(tiny_qwen3_vl):
    with pytest.raises(
        BackendError, match="--backend transformers-pointer needs a checkpoint trained with a pointer head"
    ):
        create_backend("transformers-pointer", BackendConfig(model=tiny_qwen3_vl))
    with pytest.raises(BackendError, match="--backend transformers-pointer-views needs a checkpoint trained"):
        create_backend("transformers-pointer-views", BackendConfig(model=tiny_qwen3_vl))


def _scene_image(seed: int, size=(160, 120)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    image = np.full((size[1], size[0], 3), 200, dtype=np.uint8)
    x, y = int(rng.integers(10, size[0] - 40)), int(rng.integers(10, size[1] - 40))
    image[y : y + 30, x : x + 30] = rng.integers(0, 256, 3)
    return image


@pytest.fixture(scope="module")
def pointed_model(tmp_path_factory):
    """The embedded default model (trained with a pointer head), copied so the test owns the folder."""
    from unilm_nav.checkpoints.resolve import resolve_checkpoint

    source = resolve_checkpoint("unilm-nav-tiny").path
    target = tmp_path_factory.mktemp("pointed") / "model"
    shutil.copytree(source, target)
    return str(target)


def test_the_engine_reads_the_point_from_the_head_and_keeps_the_models_own_text(pointed_model):
    from unilm_nav.engine.episode import Task
    from unilm_nav.engine.prompts.stages import affordance_prompt

    fmt = get_format("qwen3-vl")
    sampling = SamplingParams(max_new_tokens=96)
    prompt = affordance_prompt(Task("pick", "red cup", "table"), fmt)  # the pipeline's own affordance prompt

    def request(seed, stage="affordance"):
        return Request(
            text=prompt, images=(_scene_image(seed),), stage=stage, sampling=sampling, grammar=fmt.grammar()
        )

    requests = [request(0), request(1), request(2, stage="view_selection"), request(3)]
    plain = create_backend("transformers", BackendConfig(model=pointed_model, device="cpu"))
    read = create_backend("transformers-pointer", BackendConfig(model=pointed_model, device="cpu"))
    own, pointed = plain.generate(requests), read.generate(requests)
    for i, (mine, theirs) in enumerate(zip(own, pointed)):
        assert (
            theirs.text == mine.text
        )  # the model's own text, and eager attention answers exactly as sdpa did
        if requests[i].stage == "view_selection":  # not a grounding stage: nothing read
            assert theirs.reading is None
            continue
        assert theirs.reading.source == "pointer-head" and theirs.reading.view is None
        u, v = theirs.reading.point
        assert 0 <= u <= 160 and 0 <= v <= 120  # original-image pixels
    # left padding must not move the head: each request read alone gives the same point as in the batch
    alone = [read.generate_one(r) for r in requests]
    for together, single in zip(pointed, alone):
        if together.reading is not None:
            assert together.reading.point == pytest.approx(single.reading.point, abs=1e-3)
    points = {tuple(np.round(g.reading.point, 1)) for g in pointed if g.reading is not None}
    assert len(points) > 1, "different images should be read to different points"


def test_the_pipeline_takes_the_read_point_over_the_parsed_one_and_notes_it(pointed_model):
    """The pipeline's affordance stage acts on ``Generation.reading.point`` (not a re-parsed text), its
    record keeps the model's own text and notes the reading; the plain backend's run acts on the digits."""
    from unilm_nav.engine.pipeline import Pipeline
    from unilm_nav.engine.pipeline_config import get_preset
    from unilm_nav.engine.synthetic_episode import make_episode

    episode = make_episode()
    preset = get_preset("no_view_selection")
    runs = {}
    for name in ("transformers", "transformers-pointer"):
        backend = create_backend(name, BackendConfig(model=pointed_model, device="cpu"))
        try:
            runs[name] = Pipeline(backend, preset).run(episode)
        finally:
            backend.close()
    plain, read = (
        {s.name: s for s in runs[n].stages}["affordance"] for n in ("transformers", "transformers-pointer")
    )
    assert read.raw_texts == plain.raw_texts  # the same model text: the reading travels beside it
    assert "point read by pointer-head" in read.notes and not any("read by" in n for n in plain.notes)
    assert read.parsed != plain.parsed  # the point acted on is the head's, not the digits'


def test_unilm_nav_run_takes_the_pointer_backend_by_name(tiny_qwen3_vl, tmp_path):
    """``unilm-nav run --backend transformers-pointer`` reaches the plug-in (a checkpoint without a head
    is refused); the plain backend has no reading hook of its own."""
    from unilm_nav.engine.run_command import RunConfig, build_backends

    with pytest.raises(BackendError, match="pointer head"):
        build_backends(
            RunConfig(
                episode_dir=str(tmp_path), model=tiny_qwen3_vl, device="cpu", backend="transformers-pointer"
            )
        )
    plain = build_backends(RunConfig(episode_dir=str(tmp_path), model=tiny_qwen3_vl, device="cpu"))["default"]
    assert plain.name == "transformers" and not plain.keeps_last_batch


@given(
    st.lists(st.one_of(st.floats(0, 1), st.just(float("nan")), st.just(float("inf"))), min_size=1, max_size=8)
)
def test_the_view_is_the_first_image_holding_the_most_finite_attention(masses):
    chosen = view_choice(masses)
    assert 0 <= chosen < len(masses)
    finite = [m if np.isfinite(m) else -np.inf for m in masses]
    assert finite[chosen] == max(finite) and chosen == finite.index(max(finite))


def test_image_token_spans_split_each_rows_tokens_per_image_in_prompt_order():
    import torch

    pad = 9  # the image token; two rows, left padded: row 0 holds two images (2x2 and 1x2 cells), row 1 one
    sequences = torch.tensor([[1, pad, pad, pad, pad, 2, pad, pad, 3], [0, 0, 0, 0, 1, pad, pad, pad, 3]])
    grids = [[1, 4, 4], [1, 2, 4], [1, 2, 6]]  # merge 2: 2x2, 1x2 and 1x3 cells
    spans = image_token_spans(sequences, pad, grids, 2)
    assert [(p.tolist(), cells) for p, cells in spans[0]] == [([1, 2, 3, 4], (2, 2)), ([6, 7], (1, 2))]
    assert [(p.tolist(), cells) for p, cells in spans[1]] == [([5, 6, 7], (1, 3))]
    # grids that do not account for a row's tokens exactly leave the row out
    assert 1 not in image_token_spans(sequences, pad, [[1, 4, 4], [1, 2, 4], [1, 2, 4]], 2)


def test_the_engine_answers_the_view_its_pointer_head_attends_most(pointed_model):
    """``transformers-pointer-views``: a view-selection answer's reading is the view whose image tokens
    hold most of the head's attention at the view ID (checked against a forward pass of our own on
    prompt + completion), the model's own text is kept; ``transformers-pointer`` reads no views."""
    import torch
    from unilm_nav.engine.backends.pointer_readout import pointer_head_in
    from unilm_nav.engine.episode import Task
    from unilm_nav.engine.prompts.stages import affordance_prompt

    fmt = get_format("view-id")
    prompt = "Choose the image in which the red cup is clearly visible. " + fmt.instruction(3)

    def request(seed):
        return Request(
            text=prompt,
            images=tuple(_scene_image(seed + k) for k in range(3)),
            stage="view_selection",
            sampling=SamplingParams(max_new_tokens=16),
            grammar=fmt.grammar(3),
        )

    grounding = get_format("qwen3-vl")
    pick = Request(
        text=affordance_prompt(Task("pick", "red cup", "table"), grounding),
        images=(_scene_image(9),),
        stage="affordance",
        sampling=SamplingParams(max_new_tokens=16),
        grammar=grounding.grammar(),
    )
    requests = [request(0), request(10), request(20)]
    plain = create_backend("transformers", BackendConfig(model=pointed_model, device="cpu"))
    read = create_backend("transformers-pointer-views", BackendConfig(model=pointed_model, device="cpu"))
    own, viewed = plain.generate(requests), read.generate(requests)
    head = pointer_head_in(pointed_model)
    for request_, mine, theirs in zip(requests, own, viewed):
        assert theirs.reading is not None and theirs.reading.view is not None
        assert theirs.text == mine.text
        encoded = read.encode(request_)
        completion = read.tokenizer.decode(list(theirs.token_ids), skip_special_tokens=False)
        inputs = read.model_inputs([encoded.prompt + completion], [encoded.images])
        ids = inputs["input_ids"][0]
        digit = next(i for i in range(len(ids) - 1, 0, -1) if read.tokenizer.decode([int(ids[i])]).isdigit())
        with torch.no_grad():
            attention = read.model(**inputs, output_attentions=True).attentions[head.layer][
                0, head.head, digit - 1
            ]
        positions = (ids == read.tokenizer.convert_tokens_to_ids("<|image_pad|>")).nonzero()[:, 0]
        masses = [float(attention[chunk].sum()) for chunk in positions.chunk(3)]
        assert theirs.reading.view == int(np.argmax(masses)), masses
    alone = [read.generate_one(r) for r in requests]
    assert [g.reading.view for g in alone] == [
        g.reading.view for g in viewed
    ]  # left padding does not move it
    points_only = create_backend("transformers-pointer", BackendConfig(model=pointed_model, device="cpu"))
    assert all(g.reading is None for g in points_only.generate(requests))
    assert points_only.generate_one(pick).text == plain.generate_one(pick).text

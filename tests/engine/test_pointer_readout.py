"""The pointer readout: the affordance point read from a checkpoint's pointer head, served by the engine."""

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
    rewrite_first_point,
    rewrite_view,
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
    assert first_coordinate_digit(tokenizer.encode('{"view": "none"}', add_special_tokens=False), 0, decode) is None


def test_rewrite_puts_the_readout_point_in_the_formats_own_text():
    fmt = get_format("qwen3-vl")
    geometry = ImageGeometry(width=240, height=320)
    text = '[{"point_2d": [552, 27], "label": "yellow apple"}]'
    rewritten = rewrite_first_point(text, (120.0, 80.0), fmt, geometry)
    answer = fmt.parse(rewritten, geometry)
    assert answer.labels == ("yellow apple",)
    assert (answer.points[0].u, answer.points[0].v) == pytest.approx((120.0, 80.0), abs=0.5)
    assert rewrite_first_point("no point here", (1.0, 1.0), fmt, geometry) is None
    clamped = fmt.parse(rewrite_first_point(text, (500.0, -3.0), fmt, geometry), geometry).points[0]
    assert (clamped.u, clamped.v) == pytest.approx((240.0, 0.0), abs=0.5)


def test_the_pointer_head_comes_from_unilm_nav_json_or_the_tune_record(tmp_path):
    record = {"tune": {"pointer": {"weight": 1.0, "layer": -2, "head": 3}}}
    assert pointer_head_of({}, record) == PointerHead(-2, 3)
    assert pointer_head_of({}, {"tune": {"pointer": {"weight": 0.0, "layer": -2, "head": 3}}}) is None
    assert pointer_head_of({}, None) is None
    assert pointer_head_of({"pointer_head": {"layer": 1, "head": 0}}, record) == PointerHead(1, 0)
    (tmp_path / "tune_config.json").write_text(json.dumps(record))
    assert pointer_head_in(tmp_path) == PointerHead(-2, 3)
    (tmp_path / "unilm_nav.json").write_text("{broken")
    with pytest.raises(ValueError, match="unilm_nav.json"):
        pointer_head_in(tmp_path)


def test_a_checkpoint_without_a_pointer_head_the_replay_backend_and_vllm_are_refused(tiny_qwen3_vl, tmp_path):
    with pytest.raises(BackendError, match="pointer head"):
        create_backend("transformers", BackendConfig(model=tiny_qwen3_vl, pointer_readout=True))
    with pytest.raises(BackendError, match="--pointer-views needs a checkpoint trained with a pointer head"):
        create_backend("transformers", BackendConfig(model=tiny_qwen3_vl, pointer_views=True))
    with pytest.raises(BackendError, match="--pointer-views"):
        create_backend("vllm", BackendConfig(model=tiny_qwen3_vl, pointer_views=True))
    answers = tmp_path / "answers.jsonl"
    answers.write_text(json.dumps({"stage": "affordance", "text": "[(1, 2)]"}) + "\n")
    with pytest.raises(BackendError, match="replay"):
        create_backend("replay", BackendConfig(answers=str(answers), pointer_readout=True))
    with pytest.raises(BackendError, match="vLLM"):  # refused before vLLM is even looked for
        create_backend("vllm", BackendConfig(model=tiny_qwen3_vl, pointer_readout=True))


def _scene_image(seed: int, size=(160, 120)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    image = np.full((size[1], size[0], 3), 200, dtype=np.uint8)
    x, y = int(rng.integers(10, size[0] - 40)), int(rng.integers(10, size[1] - 40))
    image[y:y + 30, x:x + 30] = rng.integers(0, 256, 3)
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
        return Request(text=prompt, images=(_scene_image(seed),), stage=stage, sampling=sampling, grammar=fmt.grammar())

    requests = [request(0), request(1), request(2, stage="view_selection"), request(3)]
    plain = create_backend("transformers", BackendConfig(model=pointed_model, device="cpu"))
    read = create_backend("transformers", BackendConfig(model=pointed_model, device="cpu", pointer_readout=True))
    own, pointed = plain.generate(requests), read.generate(requests)
    for i, (mine, theirs) in enumerate(zip(own, pointed)):
        if requests[i].stage == "view_selection":  # not a grounding stage: untouched
            assert theirs.text == mine.text and theirs.pointer_readout is None
            continue
        assert theirs.model_text == mine.text  # eager attention answers exactly as sdpa did
        geometry = ImageGeometry.from_sizes(theirs.original_sizes[0], theirs.resized_sizes[0])
        point = fmt.parse(theirs.text, geometry).points[0]
        assert (point.u, point.v) == pytest.approx(theirs.pointer_readout, abs=0.2 + 160 / 1000)
    # left padding must not move the head: each request read alone gives the same point as in the batch
    alone = [read.generate_one(r) for r in requests]
    for together, single in zip(pointed, alone):
        if together.pointer_readout is not None:
            assert together.pointer_readout == pytest.approx(single.pointer_readout, abs=1e-3)
    points = {tuple(np.round(g.pointer_readout, 1)) for g in pointed if g.pointer_readout is not None}
    assert len(points) > 1, "different images should be read to different points"



def test_the_readout_writes_in_the_format_the_caller_parses(pointed_model):
    """A pipeline asking in another grounding format (``PipelineConfig.point_format``) gets the
    readout's point back in that format, not in the checkpoint's own."""
    from unilm_nav.engine.episode import Task
    from unilm_nav.engine.prompts.stages import affordance_prompt

    fmt = get_format("normalized")
    request = Request(text=affordance_prompt(Task("pick", "red cup", "table"), fmt), images=(_scene_image(4),),
                      stage="affordance", sampling=SamplingParams(max_new_tokens=48), grammar=fmt.grammar(),
                      answer_format=fmt.name)
    read = create_backend("transformers", BackendConfig(model=pointed_model, device="cpu", pointer_readout=True))
    generation = read.generate_one(request)
    assert generation.pointer_readout is not None and generation.model_text
    geometry = ImageGeometry.from_sizes(generation.original_sizes[0], generation.resized_sizes[0])
    point = fmt.parse(generation.text, geometry).points[0]
    assert (point.u, point.v) == pytest.approx(generation.pointer_readout, abs=0.2 + 160 / 1000)


def test_unilm_nav_run_passes_the_readout_to_its_backend(tiny_qwen3_vl, tmp_path):
    """``unilm-nav run --pointer-readout`` reaches the backend (a checkpoint without a head is refused)."""
    from unilm_nav.engine.run_command import RunConfig, build_backends

    with pytest.raises(BackendError, match="pointer head"):
        build_backends(RunConfig(episode_dir=str(tmp_path), model=tiny_qwen3_vl, device="cpu", pointer_readout=True))
    assert build_backends(RunConfig(episode_dir=str(tmp_path), model=tiny_qwen3_vl, device="cpu"))["default"].pointer_head is None


@given(st.lists(st.one_of(st.floats(0, 1), st.just(float("nan")), st.just(float("inf"))), min_size=1, max_size=8))
def test_the_view_is_the_first_image_holding_the_most_finite_attention(masses):
    chosen = view_choice(masses)
    assert 0 <= chosen < len(masses)
    finite = [m if np.isfinite(m) else -np.inf for m in masses]
    assert finite[chosen] == max(finite) and chosen == finite.index(max(finite))


def test_image_token_spans_split_each_rows_tokens_per_image_in_prompt_order():
    import torch

    pad = 9  # the image token; two rows, left padded: row 0 holds two images (2x2 and 1x2 cells), row 1 one
    sequences = torch.tensor([[1, pad, pad, pad, pad, 2, pad, pad, 3],
                              [0, 0, 0, 0, 1, pad, pad, pad, 3]])
    grids = [[1, 4, 4], [1, 2, 4], [1, 2, 6]]  # merge 2: 2x2, 1x2 and 1x3 cells
    spans = image_token_spans(sequences, pad, grids, 2)
    assert [(p.tolist(), cells) for p, cells in spans[0]] == [([1, 2, 3, 4], (2, 2)), ([6, 7], (1, 2))]
    assert [(p.tolist(), cells) for p, cells in spans[1]] == [([5, 6, 7], (1, 3))]
    # grids that do not account for a row's tokens exactly leave the row out
    assert 1 not in image_token_spans(sequences, pad, [[1, 4, 4], [1, 2, 4], [1, 2, 4]], 2)


def test_rewrite_view_writes_the_formats_own_text_and_refuses_what_does_not_parse():
    fmt = get_format("view-id")
    assert fmt.parse(rewrite_view('{"ID": 2}', 4, fmt, 5), None, 5).view_id == 4
    assert rewrite_view("no idea", 1, fmt, 5) is None
    assert rewrite_view('{"ID": 2}', 5, fmt, 5) is None  # out of range: the model's own answer stays


def test_the_engine_answers_the_view_its_pointer_head_attends_most(pointed_model):
    """``pointer_views``: a view-selection answer becomes the view whose image tokens hold most of the
    head's attention at the view ID (checked against a forward pass of our own on prompt + completion),
    the model's own text is kept, and affordance requests are not touched without ``pointer_readout``."""
    import torch
    from unilm_nav.engine.backends.pointer_readout import pointer_head_in
    from unilm_nav.engine.episode import Task
    from unilm_nav.engine.prompts.stages import affordance_prompt

    fmt = get_format("view-id")
    prompt = "Choose the image in which the red cup is clearly visible. " + fmt.instruction(3)

    def request(seed):
        return Request(text=prompt, images=tuple(_scene_image(seed + k) for k in range(3)), stage="view_selection",
                       sampling=SamplingParams(max_new_tokens=16), grammar=fmt.grammar(3), answer_format=fmt.name)

    grounding = get_format("qwen3-vl")
    pick = Request(text=affordance_prompt(Task("pick", "red cup", "table"), grounding), images=(_scene_image(9),),
                   stage="affordance", sampling=SamplingParams(max_new_tokens=16), grammar=grounding.grammar())
    requests = [request(0), request(10), request(20)]
    plain = create_backend("transformers", BackendConfig(model=pointed_model, device="cpu"))
    read = create_backend("transformers", BackendConfig(model=pointed_model, device="cpu", pointer_views=True))
    own, viewed = plain.generate(requests), read.generate(requests)
    head = pointer_head_in(pointed_model)
    for request_, mine, theirs in zip(requests, own, viewed):
        assert theirs.view_readout is not None and fmt.parse(theirs.text, None, 3).view_id == theirs.view_readout
        assert theirs.model_text == mine.text
        encoded = read.encode(request_)
        completion = read.tokenizer.decode(list(theirs.token_ids), skip_special_tokens=False)
        inputs = read.model_inputs([encoded.prompt + completion], [encoded.images])
        ids = inputs["input_ids"][0]
        digit = next(i for i in range(len(ids) - 1, 0, -1) if read.tokenizer.decode([int(ids[i])]).isdigit())
        with torch.no_grad():
            attention = read.model(**inputs, output_attentions=True).attentions[head.layer][0, head.head, digit - 1]
        positions = (ids == read.tokenizer.convert_tokens_to_ids("<|image_pad|>")).nonzero()[:, 0]
        masses = [float(attention[chunk].sum()) for chunk in positions.chunk(3)]
        assert theirs.view_readout == int(np.argmax(masses)), masses
    alone = [read.generate_one(r) for r in requests]
    assert [g.view_readout for g in alone] == [g.view_readout for g in viewed]  # left padding does not move it
    untouched = read.generate_one(pick)
    assert untouched.pointer_readout is None and untouched.text == plain.generate_one(pick).text

"""The transformers backend on tiny real-architecture checkpoints: loading, batching, no drift."""

from __future__ import annotations

import json

import numpy as np
import pytest
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.engine.formats import get_format
from unilm_nav.engine.types import Grammar, ImageSize, Request, SamplingParams


def _images(n: int, seed: int, size=(200, 150)) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    return tuple(rng.integers(0, 256, (size[0], size[1], 3), dtype=np.uint8) for _ in range(n))


def _mixed_requests(max_new_tokens: int = 12) -> list[Request]:
    sampling = SamplingParams(max_new_tokens=max_new_tokens)
    return [
        Request(text="Point to the red cup.", images=_images(1, 0), sampling=sampling),
        Request(text="Which view shows the table?", images=_images(5, 1), sampling=sampling),
        Request(text="Describe the robot.", sampling=sampling),
        Request(
            text="Where can the bottle be placed?", images=_images(2, 2, size=(96, 128)), sampling=sampling
        ),
    ]


@pytest.mark.parametrize("fixture", ["tiny_qwen3_vl", "tiny_qwen2_5_vl"])
def test_tiny_checkpoint_loads_offline_and_generates(fixture, request):
    path = request.getfixturevalue(fixture)
    backend = create_backend("transformers", BackendConfig(model=path))
    image = _images(1, 3, size=(130, 170))
    generation = backend.generate_one(
        Request(text="Point to the cup.", images=image, sampling=SamplingParams(max_new_tokens=8))
    )
    assert 0 < generation.completion_tokens <= 8
    assert generation.original_sizes == (ImageSize(170, 130),)
    factor = 32 if fixture == "tiny_qwen3_vl" else 28
    resized = generation.resized_sizes[0]
    assert resized.width % factor == 0 and resized.height % factor == 0
    assert backend.coordinate_format == ("qwen3-vl" if fixture == "tiny_qwen3_vl" else "qwen2.5-vl")


def test_batched_greedy_equals_unbatched(qwen3_backend):
    requests = _mixed_requests()
    batched = qwen3_backend.generate(requests)
    alone = [qwen3_backend.generate_one(r) for r in requests]
    assert [g.token_ids for g in batched] == [g.token_ids for g in alone]
    assert len({g.text for g in batched}) > 1, (
        "a random tiny model should answer different prompts differently"
    )


def test_engine_equals_plain_transformers_generate(tiny_qwen3_vl, qwen3_backend):
    """Same inputs through a hand-written transformers + qwen-vl-utils path give the same tokens."""
    import torch
    from PIL import Image
    from qwen_vl_utils import process_vision_info
    from transformers import AutoProcessor, Qwen3VLForConditionalGeneration

    processor = AutoProcessor.from_pretrained(tiny_qwen3_vl, local_files_only=True)
    model = Qwen3VLForConditionalGeneration.from_pretrained(tiny_qwen3_vl, local_files_only=True).eval()
    images = _images(2, 7, size=(250, 190))
    content = [{"type": "image", "image": Image.fromarray(i)} for i in images] + [
        {"type": "text", "text": "Find the mug."}
    ]
    messages = [{"role": "user", "content": content}]
    text = processor.apply_chat_template(messages, tokenize=False, add_generation_prompt=True)
    image_inputs, _ = process_vision_info(messages, image_patch_size=16)
    max_pixels = qwen3_backend.budget.max_pixels
    inputs = processor(text=[text], images=image_inputs, return_tensors="pt", do_resize=False)
    assert all(i.size[0] * i.size[1] <= max_pixels for i in image_inputs)
    with torch.no_grad():
        out = model.generate(
            **inputs,
            max_new_tokens=10,
            do_sample=False,
            eos_token_id=qwen3_backend.stop_token_ids,
            pad_token_id=qwen3_backend.pad_token_id,
        )
    reference = out[0, inputs["input_ids"].shape[1] :].tolist()
    ours = qwen3_backend.generate_one(
        Request(text="Find the mug.", images=images, sampling=SamplingParams(max_new_tokens=10))
    )
    assert list(ours.token_ids) == reference[: len(ours.token_ids)]
    assert tuple((i.size[0], i.size[1]) for i in image_inputs) == tuple(
        (s.width, s.height) for s in ours.resized_sizes
    )


def test_max_new_tokens_is_a_hard_cap(qwen3_backend):
    generation = qwen3_backend.generate_one(Request(text="Talk.", sampling=SamplingParams(max_new_tokens=5)))
    assert generation.completion_tokens <= 5


def test_sampling_is_seeded(qwen3_backend):
    sampling = SamplingParams(temperature=1.0, top_p=0.9, top_k=50, max_new_tokens=10, seed=4)
    first = qwen3_backend.generate_one(Request(text="Point.", images=_images(1, 5), sampling=sampling))
    again = qwen3_backend.generate_one(Request(text="Point.", images=_images(1, 5), sampling=sampling))
    assert first.token_ids == again.token_ids


# The engine's own qwen3-vl answer constraint (bounded integers, a printable bounded label).
POINT_SCHEMA = get_format("qwen3-vl").grammar().value


def _check_point_answer(text: str) -> None:
    value = json.loads(text)
    assert isinstance(value, list) and len(value) == 1
    point = value[0]["point_2d"]
    assert len(point) == 2 and all(isinstance(c, int) and 0 <= c <= 1000 for c in point)
    assert isinstance(value[0]["label"], str)


def test_constrained_generation_yields_schema_json(qwen3_backend):
    grammar = Grammar("json_schema", POINT_SCHEMA)
    requests = [
        Request(
            text=f"Point to object {i}.",
            images=_images(1, i),
            grammar=grammar,
            sampling=SamplingParams(max_new_tokens=64),
        )
        for i in range(4)
    ]
    requests.append(Request(text="Free text in the same batch.", sampling=SamplingParams(max_new_tokens=64)))
    generations = qwen3_backend.generate(requests)
    for generation in generations[:4]:
        _check_point_answer(generation.text)
        assert generation.finish_reason == "stop"
    with pytest.raises(json.JSONDecodeError):
        json.loads(generations[4].text)  # the unconstrained row was left free


def test_thinking_model_decodes_in_two_phases(tiny_qwen3_vl_thinking):
    backend = create_backend("transformers", BackendConfig(model=tiny_qwen3_vl_thinking))
    assert backend.thinking
    sampling = SamplingParams(max_new_tokens=64, thinking_budget=16)
    generation = backend.generate_one(
        Request(
            text="Point to the cup.",
            images=_images(1, 9),
            grammar=Grammar("json_schema", POINT_SCHEMA),
            sampling=sampling,
        )
    )
    assert "</think>" in generation.text
    answer = generation.text.split("</think>", 1)[1]
    _check_point_answer(answer.strip())
    assert len(backend.tokenizer(generation.reasoning)["input_ids"]) <= 16 + 2


def test_thinking_model_unconstrained_still_works(tiny_qwen3_vl_thinking):
    backend = create_backend("transformers", BackendConfig(model=tiny_qwen3_vl_thinking))
    generation = backend.generate_one(
        Request(text="Hi.", sampling=SamplingParams(max_new_tokens=6, thinking_budget=4))
    )
    assert 0 < generation.completion_tokens <= 10

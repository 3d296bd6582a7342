"""One bad request never costs the others their answers (issue 28): a prompt longer than the model's
context fails alone before batching, a request that fails in its batch is isolated by splitting the
batch, and the pipeline fails only that episode's stage."""

from __future__ import annotations

import numpy as np
import pytest
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.engine.backends.prompting import context_length, prompt_token_count
from unilm_nav.engine.formats import get_format
from unilm_nav.engine.types import Request, SamplingParams


@pytest.fixture(scope="module")
def backend(tiny_qwen3_vl):
    served = create_backend(
        "transformers", BackendConfig(model=tiny_qwen3_vl, device="cpu", max_batch_size=8)
    )
    yield served
    served.close()


def _image(seed: int, size=(96, 64)) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)


def _request(seed: int, text: str = "Where is the red cup?") -> Request:
    fmt = get_format("qwen3-vl")
    return Request(
        text=text + " " + fmt.instruction(),
        images=(_image(seed),),
        stage="affordance",
        sampling=SamplingParams(max_new_tokens=12),
        grammar=fmt.grammar(),
        request_id=str(seed),
    )


def test_the_token_count_before_batching_is_what_the_processor_makes(backend):
    for seed, size in enumerate([(96, 64), (64, 96), (320, 240)]):
        request = Request(text="Describe this.", images=(_image(seed, size), _image(seed + 9, (64, 64))))
        encoded = backend.encode(request)
        inputs = backend.model_inputs([encoded.prompt], [encoded.images])
        assert prompt_token_count(backend.tokenizer, backend.processor.image_processor, encoded) == int(
            inputs["input_ids"].shape[1]
        )


def test_a_prompt_longer_than_the_context_fails_alone_and_the_batch_keeps_its_answers(backend):
    context = context_length(backend.model.config)
    words = " ".join(["cup"] * (context + 10))  # each word at least one token: past the context
    requests = [_request(1), _request(2, words), _request(3)]
    together = backend.generate(requests)
    assert together[1].finish_reason == "error" and together[1].text == ""
    assert "more than the model's context" in together[1].error and str(context) in together[1].error
    assert together[1].prompt_tokens > context
    alone = [backend.generate_one(requests[0]), backend.generate_one(requests[2])]
    assert [g.text for g in (together[0], together[2])] == [g.text for g in alone]
    assert all(g.error == "" and g.finish_reason in ("stop", "length") for g in (together[0], together[2]))


def test_a_request_that_fails_inside_its_batch_is_isolated_by_splitting(backend, monkeypatch):
    """A batch that raises (as out of memory does) is split until the failing request stands alone;
    the failure is the real error the model's forward pass raised, on a real batch."""
    requests = [_request(seed) for seed in range(5)]
    expected = [backend.generate_one(r).text for r in requests]
    poisoned = requests[3].images[0]
    original = backend._run_group

    def run_group(batch, encoded):  # the model raises whenever the poisoned image is in the batch
        if any(any(image is poisoned for image in r.images) for r in batch):
            raise RuntimeError("CPU out of memory: tried to allocate 6.4 GB")
        return original(batch, encoded)

    monkeypatch.setattr(backend, "_run_group", run_group)
    answers = backend.generate(requests)
    assert answers[3].finish_reason == "error" and "out of memory" in answers[3].error
    assert [a.text for i, a in enumerate(answers) if i != 3] == [t for i, t in enumerate(expected) if i != 3]


def test_the_pipeline_fails_only_the_episode_whose_request_could_not_be_served(backend):
    from unilm_nav.engine.episode import Task
    from unilm_nav.engine.pipeline import Pipeline
    from unilm_nav.engine.pipeline_config import get_preset
    from unilm_nav.engine.synthetic_episode import make_episode

    context = context_length(backend.model.config)
    good = make_episode()
    long_name = " ".join(
        ["mug"] * 48
    )  # within the name limit (200 characters); too long for the context below
    bad = make_episode()
    bad = type(bad)(**{**vars(bad), "task": Task("pick", long_name, "table"), "episode_id": "too-long"})
    small = create_backend("transformers", BackendConfig(model=backend.config.model, device="cpu"))
    small.model.config.text_config.max_position_embeddings = (
        620  # the good prompt (~600 with its answer) fits, the long name does not
    )
    try:
        results = Pipeline(small, get_preset("no_view_selection")).run_batch([good, bad])
    finally:
        small.close()
    assert context > 620
    assert results[1].status == "failed" and results[1].failed_stage == "affordance"
    assert "backend error" in results[1].failure and "context of 620" in results[1].failure
    assert results[0].failed_stage != "affordance", results[0].failure

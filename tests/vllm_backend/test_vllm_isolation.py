"""One bad request fails alone in the vLLM backend, as in the transformers backend (issue 28, item 4):
a prompt past ``max_model_len`` or with too many images is refused before the batch, and a batch vLLM
refuses is split until the refused request stands alone; the others' answers are unchanged."""

from __future__ import annotations

import pytest
from test_vllm_parity import SKIP_REASON, TEST_EXTRA, VLLM_AVAILABLE, _images, free_requests
from unilm_nav.engine.backends.base import BackendError
from unilm_nav.engine.types import Request, SamplingParams

pytestmark = [pytest.mark.vllm, pytest.mark.skipif(not VLLM_AVAILABLE, reason=SKIP_REASON)]

SMALL_CONTEXT = TEST_EXTRA + (("max_model_len", 2048), ("max_images", 5))


@pytest.fixture(scope="module")
def engine(vllm_tiny_qwen3_vl, vllm_engines, hf_engines):
    hf_engines.close()
    return vllm_engines.get(vllm_tiny_qwen3_vl, None, SMALL_CONTEXT)


def _texts(generations):
    return [(g.text, g.finish_reason, g.error) for g in generations]


def test_a_prompt_past_max_model_len_fails_alone(engine):
    good = free_requests()
    too_long = Request(text="word " * 4000, sampling=SamplingParams(max_new_tokens=8))
    alone = engine.generate(good)
    mixed = engine.generate(good[:2] + [too_long] + good[2:])
    failed = mixed.pop(2)
    assert _texts(mixed) == _texts(alone)
    assert failed.finish_reason == "error" and failed.text == ""
    assert "2048 (max_model_len)" in failed.error, failed.error
    assert failed.prompt_tokens > 2048  # counted before the batch, as the processor counts


def test_too_many_images_fail_alone(engine):
    good = free_requests()[:2]
    crowded = Request(text="Which view?", images=_images(6, 9), sampling=SamplingParams(max_new_tokens=8))
    answers = engine.generate([crowded] + good)
    assert answers[0].finish_reason == "error" and "6 images" in answers[0].error
    assert _texts(answers[1:]) == _texts(engine.generate(good))


def test_a_refused_batch_is_split_until_the_refused_request_stands_alone(engine, monkeypatch):
    """vLLM refusing a batch (``LLM.generate`` raising ``ValueError`` for one prompt in it) costs only that
    prompt: the refusal is planted in vLLM's own ``generate`` for the one poisoned prompt."""
    good = free_requests()
    poisoned = Request(text="POISON: refuse me", sampling=SamplingParams(max_new_tokens=8))
    expected = engine.generate(good)
    real_generate = engine.llm.generate
    batches: list[int] = []

    def refusing(prompts, *args, **kwargs):
        batches.append(len(prompts))
        if any("POISON" in p["prompt"] for p in prompts):
            raise ValueError("this prompt is refused")
        return real_generate(prompts, *args, **kwargs)

    monkeypatch.setattr(engine.llm, "generate", refusing)
    answers = engine.generate(good[:3] + [poisoned] + good[3:])
    failed = answers.pop(3)
    assert failed.finish_reason == "error" and "this prompt is refused" in failed.error
    assert _texts(answers) == _texts(expected)
    assert batches[0] == 6 and 1 in batches  # the whole batch first, the refused prompt alone at last


def test_the_stage_asker_fails_only_the_bad_episode(engine):
    from unilm_nav.engine.stage_asker import Question, ask

    good = free_requests()[:2]
    too_long = Request(text="word " * 4000, sampling=SamplingParams(max_new_tokens=8))
    questions = [
        Question(r, parse=lambda g: g.text, reminder=lambda e: "") for r in (good[0], too_long, good[1])
    ]
    records = ask(engine, questions, max_retries=1)
    assert [r.ok for r in records] == [True, False, True]
    assert "max_model_len" in records[1].error


def test_a_missing_vllm_argument_is_refused_before_the_engine_starts(vllm_tiny_qwen3_vl):
    from unilm_nav.engine.backends import BackendConfig, create_backend

    with pytest.raises(BackendError, match="did you mean 'max_model_len'"):
        create_backend("vllm", BackendConfig(model=vllm_tiny_qwen3_vl, extra=(("max_model_lenn", 64),)))

"""vLLM against the transformers backend on tiny real-architecture checkpoints: the same requests must
give the same greedy tokens, the same constrained answers and the same LoRA effect.

Grounding through vLLM has regressed against transformers upstream (shifted points at equal inputs),
so equality is checked token for token, with the resized sizes and prompt lengths that show both saw
the same pixels. Both backends run in this interpreter (.venv-vllm: vLLM's pinned transformers and
torch), so a difference is vLLM's model or processor code, not a library version.
"""

from __future__ import annotations

import numpy as np
import pytest
from unilm_nav.engine.backends.vllm_compat import vllm_installed
from unilm_nav.engine.types import Grammar, Request, SamplingParams

VLLM_AVAILABLE = vllm_installed()
SKIP_REASON = (
    "vLLM is not importable in this interpreter; build .venv-vllm with scripts/setup_vllm_cpu.sh and run "
    ".venv-vllm/bin/python -m pytest -m vllm tests/vllm (or .ci/run-vllm)"
)
# A small KV-cache reservation (a share of RAM on CPU): the tiny models need a few MB.
TEST_EXTRA = (("gpu_memory_utilization", 0.1),)
pytestmark = [pytest.mark.vllm, pytest.mark.skipif(not VLLM_AVAILABLE, reason=SKIP_REASON)]


def _images(n: int, seed: int, size=(200, 150)) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    return tuple(rng.integers(0, 256, (size[0], size[1], 3), dtype=np.uint8) for _ in range(n))


def free_requests(max_new_tokens: int = 16) -> list[Request]:
    """Text-only, one image, five images (the pipeline's K views), off-grid sizes, a system prompt."""
    s = SamplingParams(max_new_tokens=max_new_tokens)
    return [
        Request(text="Point to the red cup.", images=_images(1, 0), sampling=s),
        Request(text="Which view shows the table best?", images=_images(5, 1, size=(150, 200)), sampling=s),
        Request(text="Describe the robot.", sampling=s),
        Request(
            text="Where can the bottle go?",
            images=_images(2, 2, size=(97, 131)),
            sampling=s,
            system="You are a mobile manipulator.",
        ),
        Request(text="Point to the mug.", images=_images(1, 3, size=(480, 640)), sampling=s),
    ]


def constrained_requests(num_views: int = 5) -> list[Request]:
    """The engine's real answer grammars: a JSON schema, a regex and an EBNF concatenation."""
    from unilm_nav.engine.formats.registry import get_format
    from unilm_nav.engine.grammar_ops import concat_grammars

    s = SamplingParams(max_new_tokens=64)
    point = get_format("qwen3-vl").grammar()
    view = get_format("view-id").grammar(num_views=num_views)
    pose = get_format("base-pose").grammar()
    merged = concat_grammars([view, point])
    assert (point.kind, pose.kind, merged.kind) == ("json_schema", "regex", "ebnf")
    views = _images(num_views, 10, size=(150, 200))
    return [
        Request(
            text="Point to the cup.", images=_images(1, 11), sampling=s, grammar=point, stage="affordance"
        ),
        Request(text="Which view?", images=views, sampling=s, grammar=view, stage="view_selection"),
        Request(
            text="Where should the base go?",
            images=_images(1, 12),
            sampling=s,
            grammar=pose,
            stage="base_pose",
        ),
        Request(text="View, then point.", images=views, sampling=s, grammar=merged, stage="merged"),
    ] + [
        Request(text=f"Point to object {i}.", images=_images(1, 20 + i), sampling=s, grammar=point)
        for i in range(3)
    ]


def assert_same_generations(ours, reference) -> None:
    assert len(ours) == len(reference)
    for i, (a, b) in enumerate(zip(ours, reference)):
        assert a.resized_sizes == b.resized_sizes, f"request {i}: vision tower saw other sizes"
        assert a.prompt_tokens == b.prompt_tokens, f"request {i}: prompt lengths differ (image tokens?)"
        assert list(a.token_ids) == list(b.token_ids), f"request {i}: {a.text!r} != {b.text!r}"
        assert a.text == b.text and a.reasoning == b.reasoning
        assert a.finish_reason == b.finish_reason


def _pair(hf_engines, vllm_engines, model, requests, adapter=None):
    reference = hf_engines.get(model, adapter).generate(requests)
    hf_engines.close()  # free the CPU cores before vLLM's engine processes start
    return vllm_engines.get(model, adapter, TEST_EXTRA).generate(requests), reference


@pytest.mark.parametrize("fixture", ["vllm_tiny_qwen3_vl", "vllm_tiny_qwen2_5_vl"])
def test_greedy_and_constrained_match_transformers(fixture, request, hf_engines, vllm_engines):
    from unilm_nav.engine.formats.registry import get_format
    from unilm_nav.engine.formats.types import ImageGeometry

    model = request.getfixturevalue(fixture)
    requests = free_requests() + constrained_requests()
    ours, reference = _pair(hf_engines, vllm_engines, model, requests)
    assert_same_generations(ours, reference)
    assert len({g.text for g in ours[:5]}) > 1, (
        "a random tiny model should answer different prompts differently"
    )
    formats = {"affordance": "qwen3-vl", "view_selection": "view-id", "base_pose": "base-pose"}
    parsed = 0
    for request_, a, b in zip(requests, ours, reference):
        if request_.stage in formats:  # constrained answers parse, to the same values in both
            answer_format = get_format(formats[request_.stage])
            geometry = ImageGeometry.from_sizes(a.original_sizes[0], a.resized_sizes[0])
            mine, theirs = (answer_format.try_parse(g.text, geometry, num_views=5) for g in (a, b))
            assert mine.ok, mine.error
            assert mine.value == theirs.value
            parsed += 1
    assert parsed == 3


def test_every_prompt_in_one_batch_equals_one_at_a_time(vllm_tiny_qwen3_vl, vllm_engines):
    backend = vllm_engines.get(vllm_tiny_qwen3_vl, None, TEST_EXTRA)
    requests = free_requests(8) + constrained_requests()[:2]
    batched = backend.generate(requests)
    alone = [backend.generate_one(r) for r in requests]
    assert [g.token_ids for g in batched] == [g.token_ids for g in alone]


def test_seeded_sampling_repeats_whatever_the_batch(vllm_tiny_qwen3_vl, vllm_engines):
    backend = vllm_engines.get(vllm_tiny_qwen3_vl, None, TEST_EXTRA)
    sampled = Request(
        text="Point.",
        images=_images(1, 5),
        sampling=SamplingParams(temperature=1.0, top_p=0.9, top_k=50, max_new_tokens=12, seed=4),
    )
    first = backend.generate_one(sampled)
    again = backend.generate([*free_requests(4), sampled])[-1]
    assert first.token_ids == again.token_ids
    other_seed = Request(
        text=sampled.text,
        images=sampled.images,
        sampling=SamplingParams(temperature=1.0, top_p=0.9, top_k=50, max_new_tokens=12, seed=5),
    )
    assert backend.generate_one(other_seed).token_ids != first.token_ids


def test_thinking_two_phase_matches_transformers(vllm_tiny_thinking, hf_engines, vllm_engines):
    requests = [
        Request(
            text=r.text,
            images=r.images,
            grammar=r.grammar,
            stage=r.stage,
            sampling=SamplingParams(max_new_tokens=48, thinking_budget=12),
        )
        for r in constrained_requests()[:4]
    ]
    ours, reference = _pair(hf_engines, vllm_engines, vllm_tiny_thinking, requests)
    assert_same_generations(ours, reference)
    assert all("</think>" in g.text for g in ours)


def test_language_lora_changes_outputs_identically(
    vllm_tiny_qwen3_vl, language_lora, hf_engines, vllm_engines
):
    requests = free_requests() + constrained_requests()[:2]
    base = hf_engines.get(vllm_tiny_qwen3_vl).generate(requests)
    ours, reference = _pair(hf_engines, vllm_engines, vllm_tiny_qwen3_vl, requests, adapter=language_lora)
    assert_same_generations(ours, reference)
    changed = sum(a.token_ids != b.token_ids for a, b in zip(reference, base))
    assert changed >= len(requests) // 2, "the random LoRA should change most answers"


def test_vision_lora_is_served_identically_or_refused(
    vllm_tiny_qwen3_vl, vision_lora, hf_engines, vllm_engines
):
    from unilm_nav.engine.backends import BackendError
    from unilm_nav.engine.backends.vllm_compat import detect_api

    requests = free_requests()[:2] + free_requests()[4:]
    if not detect_api().vision_lora_supported("qwen3_vl"):
        with pytest.raises(BackendError, match="tune merge"):
            vllm_engines.get(vllm_tiny_qwen3_vl, vision_lora, TEST_EXTRA)
        return
    base = hf_engines.get(vllm_tiny_qwen3_vl).generate(requests)
    ours, reference = _pair(hf_engines, vllm_engines, vllm_tiny_qwen3_vl, requests, adapter=vision_lora)
    assert_same_generations(ours, reference)
    assert any(a.token_ids != b.token_ids for a, b in zip(reference, base)), "the vision LoRA changed nothing"


def test_grammar_violations_are_caught(vllm_tiny_qwen3_vl, vllm_engines):
    """The post-hoc check fails loudly on an answer the grammar forbids (as if vLLM had ignored it)."""
    from unilm_nav.engine.backends import BackendError
    from unilm_nav.engine.backends.vllm_constraints import grammar_to_ebnf

    backend = vllm_engines.get(vllm_tiny_qwen3_vl, None, TEST_EXTRA)
    ebnf = grammar_to_ebnf(Grammar("regex", r"\(\d, \d\)"))
    tokens = backend.tokenizer.encode("(1, 2)") + [backend.stop_token_ids[0]]
    backend.checker.check(ebnf, tokens, finished=True, where="ok")
    with pytest.raises(BackendError, match="forbids"):
        backend.checker.check(ebnf, backend.tokenizer.encode("hello"), finished=True, where="bad")


def test_a_vllm_without_a_constraint_api_is_refused(monkeypatch):
    """Detection fails loudly instead of serving unconstrained when neither constraint field exists."""
    from unilm_nav.engine.backends import BackendError, vllm_compat

    monkeypatch.setattr(vllm_compat, "_sampling_fields", lambda: {"temperature", "max_tokens"})
    with pytest.raises(BackendError, match="neither structured_outputs nor guided_decoding"):
        vllm_compat.detect_api.__wrapped__()


@pytest.mark.parametrize("name", ["Qwen3-VL-4B-Instruct", "Qwen3-VL-4B-Thinking", "Qwen2.5-VL-7B-Instruct"])
def test_realistic_checkpoints_match_transformers(name, realistic_checkpoints, hf_engines, vllm_engines):
    """The realistic tier (tests/conftest.py): the real 151k tokenizer, chat templates, preprocessors and
    generation configs. Equal tokens, equal sampling records (the checkpoint's generation_config.json
    applied by neither backend), and each checkpoint's own grammar."""
    from unilm_nav.engine.formats.registry import get_format

    model = realistic_checkpoints[name]
    point = get_format("qwen2.5-vl" if "2.5" in name else "qwen3-vl").grammar()
    s = SamplingParams(max_new_tokens=48, thinking_budget=12)
    requests = free_requests(12) + [
        Request(
            text=f"Point to object {i}.",
            images=_images(1, 30 + i),
            sampling=s,
            grammar=point,
            stage="affordance",
        )
        for i in range(3)
    ]
    ours, reference = _pair(hf_engines, vllm_engines, model, requests)
    assert_same_generations(ours, reference)
    assert [g.sampling for g in ours] == [g.sampling for g in reference]

"""The openai backend's pure parts: which grammar field a server version takes, the answer check that
catches a server ignoring the grammar, and lossless image transport."""

from __future__ import annotations

import base64
import io

import numpy as np
import pytest
from PIL import Image
from unilm_nav.engine.backends.openai_backend import (
    GUIDED_GRAMMAR,
    STRUCTURED_OUTPUTS,
    constrained_part,
    grammar_allows,
    grammar_body,
    grammar_field_for_version,
    parse_version,
    png_data_url,
)
from unilm_nav.engine.backends.vllm_constraints import grammar_to_ebnf
from unilm_nav.engine.formats import get_format
from unilm_nav.engine.serve.protocol import Limits, RequestProblem, chat_request


@pytest.mark.parametrize(
    "version, field",
    [
        ("0.8.5", GUIDED_GRAMMAR),
        ("0.10.1.1", GUIDED_GRAMMAR),
        ("0.10.2", STRUCTURED_OUTPUTS),
        ("0.11.0rc2", STRUCTURED_OUTPUTS),
        ("0.12.0+cu128", STRUCTURED_OUTPUTS),
        ("1.0.0", STRUCTURED_OUTPUTS),
    ],
)
def test_grammar_field_follows_vllm_versions(version, field):
    assert grammar_field_for_version(version) == field
    assert parse_version("0.11.0rc2") == (0, 11, 0) and parse_version("dev") == ()


VIEW_EBNF = grammar_to_ebnf(get_format("view-id").grammar(num_views=3))


@pytest.mark.parametrize(
    "text, complete, allowed",
    [
        ('{"ID": 2}', True, True),
        ('{"ID": 7}', True, False),  # out of range: the grammar allows views 0-2
        ('{"ID":2}', True, False),  # our separators, not a free JSON writer's
        ('The answer is {"ID": 2}', True, False),  # free text: a server that ignored the grammar
        ('{"ID": ', False, True),  # cut off by max_tokens: a prefix is fine
        ('{"ID": ', True, False),
    ],
)
def test_answer_check_catches_an_ignored_grammar(text, complete, allowed):
    assert grammar_allows(VIEW_EBNF, text, complete) is allowed


def test_constrained_part_skips_the_reasoning():
    assert constrained_part('<think>hm</think>\n\n{"ID": 1}') == '{"ID": 1}'
    assert constrained_part('{"ID": 1}') == '{"ID": 1}'


def test_grammar_body_in_each_field_and_our_server_reads_both():
    limits = Limits(10**6, 4)
    message = {"messages": [{"role": "user", "content": "which view?"}]}
    for field in (STRUCTURED_OUTPUTS, GUIDED_GRAMMAR):
        request = chat_request({**message, **grammar_body(field, VIEW_EBNF)}, limits)
        assert (request.grammar.kind, request.grammar.value) == ("ebnf", VIEW_EBNF)
    with pytest.raises(Exception, match="not one of"):
        grammar_body("guided_json", VIEW_EBNF)
    with pytest.raises(RequestProblem) as caught:
        chat_request({**message, "top_k": "many"}, limits)
    assert caught.value.status == 400 and "top_k" in caught.value.message


def test_png_data_url_is_lossless():
    image = np.random.default_rng(0).integers(0, 256, (37, 53, 3), dtype=np.uint8)
    url = png_data_url(image)
    assert url.startswith("data:image/png;base64,")
    back = np.asarray(Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB"))
    assert np.array_equal(back, image)

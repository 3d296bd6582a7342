"""Fuzz: any text gives every format either an answer or a ``FormatParseError``, never a crash.

``AnswerFormat.parse`` turns unexpected exceptions into a ``FormatParseError`` whose reason starts
with "internal parser error" (so the pipeline never crashes); these tests assert that safety net is
never needed, i.e. the parsers themselves handle every input.
"""

from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from unilm_nav.engine.formats import FormatParseError, ImageGeometry, format_names, get_format

GEOMETRY = ImageGeometry(640, 480, 644, 476)
NAMES = format_names()

# fmt: off
FRAGMENTS = [
    "{", "}", "[", "]", "(", ")", ",", ":", ";", "=", '"', "'", "\\", " ", "\n", "\t",
    '"point_2d"', '"bbox_2d"', '"bbox"', '"label"', '"x"', '"y"', '"theta"', '"ID"', '"u"', '"v"',
    '"names"', "point", "ID:", "view", "x1=", '"284"',
    "0", "1", "-1", "1000", "1001", "99999", "0.5", "-0.0", "1e309", "1e-400", "NaN", "Infinity",
    "-Infinity", "true", "None", "null", "\\u00e9", "\\ud800",
    "<think>", "</think>", "<answer>", "</answer>", "<tool_call>", "</tool_call>", "```json\n", "```",
    "<|box_start|>", "<|box_end|>", "<|object_ref_start|>", "<|object_ref_end|>", "<points ", ">",
    "json\n", "米饭",
]
# fmt: on
jsonish_text = st.lists(
    st.one_of(st.sampled_from(FRAGMENTS), st.integers(-5000, 5000).map(str), st.text(max_size=3)),
    max_size=40,
).map("".join)

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2000, 2000) | st.floats(allow_nan=True) | st.text(max_size=6),
    lambda children: (
        st.lists(children, max_size=5)
        | st.dictionaries(
            st.sampled_from(["point_2d", "bbox_2d", "label", "x", "y", "ID", "u", "v", "theta"]),
            children,
            max_size=5,
        )
    ),
    max_leaves=20,
)


def _parse_everywhere(text: str) -> None:
    for name in NAMES:
        try:
            get_format(name).parse(text, GEOMETRY, num_views=4)
        except FormatParseError as error:
            assert not error.reason.startswith("internal parser error"), f"{name}: {error.reason}"


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=200))
def test_any_text_parses_or_fails_typed(text):
    _parse_everywhere(text)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(jsonish_text)
def test_jsonish_text_parses_or_fails_typed(text):
    _parse_everywhere(text)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    value=json_values,
    cut=st.integers(0, 400),
    wrap=st.sampled_from(["{}", "```json\n{}\n```", "</think>{}", "<answer>{}", "prose {} prose"]),
)
def test_truncated_json_parses_or_fails_typed(value, cut, wrap):
    text = json.dumps(value, ensure_ascii=False)
    _parse_everywhere(wrap.replace("{}", text[:cut] if cut < len(text) else text))


@pytest.mark.parametrize(
    "text",
    [
        "[" * 5000 + "(1, 2)" + "]" * 5000,
        "{" * 3000 + '"x": 1, "y": 2' + "}" * 3000,
        '{"a": ' * 2000,
        "(" * 10000,
        '"' * 10000,
        "1," * 20000,
        "[" + "1" * 5000 + ", 2]",
        "<think>" * 100 + "</think>" * 100,
        "\x00\ufeff\u202e[(1, 2)]",
    ],
    ids=[
        "deep-lists",
        "deep-objects",
        "unclosed-objects",
        "open-parens",
        "quotes",
        "long-numbers",
        "huge-integer",
        "many-think-tags",
        "control-chars",
    ],
)
def test_pathological_inputs(text):
    _parse_everywhere(text)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("value", [None, 12, b"[(1, 2)]", ["[(1, 2)]"]])
def test_non_string_answers_fail_typed(name, value):
    with pytest.raises(FormatParseError, match="must be a str"):
        get_format(name).parse(value, GEOMETRY)

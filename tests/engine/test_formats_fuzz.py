"""Fuzz: any text gives every format either an answer or a ``FormatParseError``, never a crash.

``AnswerFormat.parse`` turns unexpected exceptions into a ``FormatParseError`` whose reason starts
with "internal parser error" (so the pipeline never crashes); these tests assert that safety net is
never needed, i.e. the parsers themselves handle every input. Every answer lies inside the image
(or the K views, or is a finite pose), and every error message stays short whatever the input
(issue 28: a megabyte answer must not come back as a megabyte message). Parse times by input size
are measured by ``parse_bench``, not asserted here.
"""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from unilm_nav.engine.formats import (
    BasePoseAnswer,
    FormatParseError,
    GroundingAnswer,
    ImageGeometry,
    ViewChoice,
    format_names,
    get_format,
)
from unilm_nav.engine.formats import base as format_base
from unilm_nav.engine.formats.base_pose import THETA_LIMIT
from unilm_nav.engine.formats.errors import EXCERPT_CHARS, MAX_REASON_CHARS
from unilm_nav.engine.formats.parse_bench import KINDS

GEOMETRY = ImageGeometry(640, 480, 644, 476)
NUM_VIEWS = 4
NAMES = format_names()
# format name + reason + the answer excerpt + its length and separators
MAX_MESSAGE_CHARS = 20 + MAX_REASON_CHARS + EXCERPT_CHARS + 60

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


def _assert_inside(name: str, answer) -> None:
    """What a parse returns is usable as is: pixels inside the image, a view among K, a finite pose."""
    if isinstance(answer, GroundingAnswer):
        assert answer.points or answer.boxes, name
        for u, v in [(p.u, p.v) for p in answer.points] + [
            corner for b in answer.boxes for corner in ((b.u1, b.v1), (b.u2, b.v2))
        ]:
            assert 0.0 <= u <= GEOMETRY.width and 0.0 <= v <= GEOMETRY.height, f"{name}: ({u}, {v})"
    elif isinstance(answer, ViewChoice):
        assert 0 <= answer.view_id < NUM_VIEWS, name
    else:
        assert isinstance(answer, BasePoseAnswer), f"{name}: {answer!r}"
        assert math.isfinite(answer.x) and math.isfinite(answer.y), name
        assert answer.theta is None or abs(answer.theta) <= THETA_LIMIT, name


def _parse_everywhere(text: str) -> None:
    for name in NAMES:
        try:
            answer = get_format(name).parse(text, GEOMETRY, num_views=NUM_VIEWS)
        except FormatParseError as error:
            assert not error.reason.startswith("internal parser error"), f"{name}: {error.reason}"
            assert len(str(error)) <= MAX_MESSAGE_CHARS, f"{name}: a {len(str(error))}-character message"
            record = error.to_dict()
            assert len(record["raw"]) <= EXCERPT_CHARS + 3 and record["raw_length"] == len(text), name
        else:
            _assert_inside(name, answer)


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


# --- huge and repeated inputs (issue 28) ------------------------------------------------------------

repeated_text = st.builds(
    lambda head, unit, count, tail: head + unit * count + tail,
    jsonish_text,
    st.one_of(st.sampled_from(FRAGMENTS), jsonish_text.filter(bool), st.text(min_size=1, max_size=8)),
    st.integers(1, 10_000),
    jsonish_text,
)


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large]
)
@given(repeated_text)
def test_repeated_text_parses_or_fails_typed(text):
    _parse_everywhere(text)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_megabyte_adversarial_answers_fail_typed_and_short(kind):
    """A 1 MB answer of each benchmark kind is refused as too long, by a short message."""
    text = KINDS[kind](1_000_000)
    for name in NAMES:
        with pytest.raises(FormatParseError) as info:
            get_format(name).parse(text, GEOMETRY, num_views=NUM_VIEWS)
        message = str(info.value)
        assert "MAX_ANSWER_CHARS" in info.value.reason, f"{name}: {info.value.reason}"
        assert len(message) <= MAX_MESSAGE_CHARS and f"({len(text)} characters)" in message
        assert info.value.raw == text  # the full text stays available to code, not in the message
        assert (
            info.value.to_dict()["raw_length"] == len(text)
            and len(info.value.to_dict()["raw"]) <= EXCERPT_CHARS + 3
        )


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_scanners_handle_adversarial_answers_without_the_cap(kind, monkeypatch):
    """With ``MAX_ANSWER_CHARS`` lifted, the scanners themselves read each kind correctly."""
    monkeypatch.setattr(format_base, "MAX_ANSWER_CHARS", 10**9)
    _parse_everywhere(KINDS[kind](format_base.MAX_ANSWER_CHARS + 20_000))


def test_reasoning_longer_than_the_answer_cap_is_still_read():
    """The cap is on the answer part: a long (closed) reasoning before a short answer parses."""
    text = "<think>" + "(5, 5) " * 40_000 + "</think>[(500, 250)]"
    assert len(text) > format_base.MAX_ANSWER_CHARS
    answer = get_format("robobrain2.5").parse(text, GEOMETRY)
    assert [(p.u, p.v) for p in answer.points] == [(320.0, 120.0)]


def test_text_over_the_total_cap_is_refused_before_reading():
    text = "</think>[(1, 2)]" + " " * format_base.MAX_TEXT_CHARS
    with pytest.raises(FormatParseError, match="MAX_TEXT_CHARS") as info:
        get_format("qwen3-vl").parse(text, GEOMETRY)
    assert len(str(info.value)) <= MAX_MESSAGE_CHARS


@pytest.mark.parametrize(
    "name, text",
    [
        ("base-pose", '{"x": "' + "a" * 100_000 + '", "y": 1}'),
        ("base-pose", '{"x": [' + "[1, 2], " * 10_000 + '], "y": 1}'),
        ("view-id", '{"ID": "' + "z" * 100_000 + '"}'),
        ("view-id", '{"' + "k" * 50_000 + '": 1, "ID": "x"}'),
        ("view-id", " ".join(f"view {i}" for i in range(10_000))),
        ("view-id", "ID " + "7" * 50_000),
    ],
    ids=[
        "long-string-value",
        "long-list-value",
        "long-view-string",
        "long-key",
        "many-views",
        "long-id-digits",
    ],
)
def test_reasons_quoting_a_value_stay_short(name, text):
    """Reasons that quote what the model wrote quote an excerpt (they also go into retry prompts)."""
    with pytest.raises(FormatParseError) as info:
        get_format(name).parse(text, GEOMETRY, num_views=NUM_VIEWS)
    assert len(info.value.reason) <= MAX_REASON_CHARS and len(str(info.value)) <= MAX_MESSAGE_CHARS

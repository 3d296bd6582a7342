"""Answer formats: real model outputs, constructed broken ones, and the registry-wide contract.

Real outputs live in ``tests/data/grounding/real_outputs.jsonl`` (see its README); expected pixels
are computed here from the records with DESIGN.md's formulas, not with the code under test.
"""

from __future__ import annotations

import json
import math
import pickle
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from unilm_nav.engine.formats import (
    BasePoseAnswer,
    CoordinateConvention,
    FormatParseError,
    GroundingAnswer,
    ImageGeometry,
    PixelBox,
    PixelPoint,
    UnknownFormatError,
    ViewChoice,
    format_names,
    get_format,
    parse_answer,
    try_parse,
)
from unilm_nav.engine.formats.base import KINDS
from unilm_nav.engine.formats.cli_parse import ParseConfig, run
from unilm_nav.engine.types import Grammar

DATA = Path(__file__).resolve().parents[1] / "data" / "grounding" / "real_outputs.jsonl"
RECORDS = [json.loads(line) for line in DATA.read_text(encoding="utf-8").splitlines() if line.strip()]
NATIVE = {"qwen3-vl", "robobrain2.5"}


def _geometry(record: dict) -> ImageGeometry:
    return ImageGeometry(**record["geometry"])


def _expected_pixels(record: dict) -> list[list[float]]:
    """DESIGN.md: native ``x / 1000 * W``; absolute ``x * W / resized_W`` (independent of the parser)."""
    g = record["geometry"]
    if record["format"] in NATIVE:
        sx, sy = g["width"] / 1000, g["height"] / 1000
    else:
        sx, sy = g["width"] / g["resized_width"], g["height"] / g["resized_height"]
    out = []
    for values in record["expected"]:
        values = values[:2] if record["expected_kind"] == "points" else values
        out.append(
            [
                min(max(v * (sx if i % 2 == 0 else sy), 0), g["width"] if i % 2 == 0 else g["height"])
                for i, v in enumerate(values)
            ]
        )
    return out


def _flat(rows) -> list[float]:
    """``pytest.approx`` compares flat sequences only."""
    return [float(value) for row in rows for value in row]


def _got(answer: GroundingAnswer, kind: str) -> list[list[float]]:
    if kind == "points":
        return [[p.u, p.v] for p in answer.points]
    return [[b.u1, b.v1, b.u2, b.v2] for b in answer.boxes]


# --- real outputs, one table per family ------------------------------------------------------------


@pytest.mark.parametrize("record", RECORDS, ids=[f"{r['id']}-{r['family']}-{r['task']}" for r in RECORDS])
def test_real_output_parses_to_expected_pixels(record):
    answer = get_format(record["format"]).parse(record["raw"], _geometry(record))
    assert _flat(_got(answer, record["expected_kind"])) == pytest.approx(
        _flat(_expected_pixels(record)), abs=1e-6
    )
    other = "boxes" if record["expected_kind"] == "points" else "points"
    assert _got(answer, other) == []
    assert answer.raw == record["raw"]


EXPECTED_LABELS = {
    "001": ("point_1",),
    "005": ("main hanging sign for Hop Inn",),
    "010": ("monitor", "laptop", "keyboard"),  # the truncated fourth box is dropped with its label
    "025": ("见义勇为的人",),
    "026": ("击掌",),
}


@pytest.mark.parametrize("record_id, labels", sorted(EXPECTED_LABELS.items()))
def test_real_output_labels(record_id, labels):
    record = next(r for r in RECORDS if r["id"] == record_id)
    assert get_format(record["format"]).parse(record["raw"], _geometry(record)).labels == labels


def test_stray_brace_and_nested_names_recover_all_boxes():
    record = next(r for r in RECORDS if r["id"] == "004")  # malformed: a lone "{" line before one entry
    answer = get_format("qwen3-vl").parse(record["raw"], _geometry(record))
    assert len(answer.boxes) == 9
    assert answer.labels[0] == "Giyu Tomioka" and answer.labels[5] == "Obanai Iguro"


THINKING = [r for r in RECORDS if r.get("thinking")]
WRAPPINGS = {
    "think-and-answer-tags": "<think>\n{thinking}\n</think>\n<answer>{raw}</answer>",
    "missing-open-think": "{thinking}\n</think>\n\n{raw}",
    "answer-tags-only": "{thinking}\n<answer>\n{raw}\n</answer>",
}


@pytest.mark.parametrize("wrapping", sorted(WRAPPINGS))
@pytest.mark.parametrize("record", THINKING, ids=[r["id"] for r in THINKING])
def test_reasoning_that_repeats_coordinates_is_ignored(record, wrapping):
    text = WRAPPINGS[wrapping].format(thinking=record["thinking"], raw=record["raw"])
    answer = get_format(record["format"]).parse(text, _geometry(record))
    assert _flat(_got(answer, record["expected_kind"])) == pytest.approx(
        _flat(_expected_pixels(record)), abs=1e-6
    )
    assert answer.answer_text == record["raw"]


def test_unclosed_think_is_a_typed_failure_not_a_guess():
    record = THINKING[0]
    with pytest.raises(FormatParseError, match="never closed"):
        get_format(record["format"]).parse("<think>\n" + record["thinking"], _geometry(record))


# --- constructed broken outputs ---------------------------------------------------------------------

G1000 = ImageGeometry(1000, 1000)  # native pixels equal model units
G640 = ImageGeometry(640, 480)
ABS = ImageGeometry(640, 480, 644, 476)
NATIVE_CASES = [
    ("fence", '```json\n[{"point_2d": [500, 250], "label": "cup"}]\n```', [(500, 250)], []),
    ("bare-json-line", 'json\n[{"point_2d": [500, 250]}]', [(500, 250)], []),
    ("prose-around", 'Sure! Here it is: [{"point_2d": [500, 250]}] Hope that helps.', [(500, 250)], []),
    ("truncated-list", '[{"point_2d": [500, 250], "label": "a"}, {"point_2d": [12', [(500, 250)], []),
    ("truncated-tuples", "[(137, 116), (169, 9", [(137, 116)], []),
    ("truncated-label-keeps-point", '[{"point_2d": [500, 250], "label": "red c', [(500, 250)], []),
    ("trailing-commas", '[{"point_2d": [1, 2],}, {"bbox_2d": [1, 2, 3, 4],},]', [(1, 2)], [(1, 2, 3, 4)]),
    ("duplicate-keys", '{"bbox": [1, 2, 3, 4], "bbox": [5, 6, 7, 8]}', [], [(1, 2, 3, 4), (5, 6, 7, 8)]),
    (
        "think-decoys",
        '<think>maybe [(10, 10)] or {"point_2d": [20, 20]}</think>[{"point_2d": [500, 500]}]',
        [(500, 500)],
        [],
    ),
    ("lone-close-think", "I could pick (10, 10) or [20, 20].</think>\n[(500, 500)]", [(500, 500)], []),
    ("answer-tags", "Reasoning says (1, 2).<answer>[(3, 4)]</answer> trailing (5, 6)", [(3, 4)], []),
    (
        "fence-beats-prose",
        'Candidates (100, 100).\n```json\n[{"point_2d": [500, 500]}]\n```\nnot (200, 200)',
        [(500, 500)],
        [],
    ),
    (
        "tool-call",
        '<tool_call>\n{"name": "click", "arguments": {"coordinate": [447, 81]}}\n</tool_call>',
        [(447, 81)],
        [],
    ),
    (
        "qwen2-box-tokens",
        "<|object_ref_start|>cup<|object_ref_end|><|box_start|>(10,20),(30,40)<|box_end|>",
        [],
        [(10, 20, 30, 40)],
    ),
    (
        "untagged-reasoning-then-answer",
        'The mug is near (100, 120), left of [40, 40].\nFinal answer: [{"point_2d": [500, 500], "label": "mug"}]',
        [(500, 500)],
        [],
    ),
    ("bare-tuple-list-in-prose", "Points: (1, 2), (3, 4), and (5, 6).", [(1, 2), (3, 4), (5, 6)], []),
    ("dict-coordinates", '{"x": 100, "y": 200, "label": "mug"}', [(100, 200)], []),
    (
        "custom-keys",
        '{"coordinates": [1, 2], "position": [3, 4], "result": [5, 6]}',
        [(1, 2), (3, 4), (5, 6)],
        [],
    ),
    ("corner-pairs-under-box", '{"bbox": [[10, 20], [30, 40]]}', [], [(10, 20, 30, 40)]),
    ("reversed-box-corners", "[30, 40, 10, 20]", [], [(10, 20, 30, 40)]),
    ("numeric-strings", '{"point": ["12", "34"]}', [(12, 34)], []),
    ("python-literal", "[{'point_2d': (7, 8), 'label': 'x'}]", [(7, 8)], []),
    ("other-numbers-ignored", '{"point_2d": [5, 6], "img_idx": 0, "size": [640, 480]}', [(5, 6)], []),
    ("value-1000-is-edge", '[{"point_2d": [1000, 1000]}]', [(1000, 1000)], []),
    ("slight-overshoot-clamps", "[(1006, -4)]", [(1000, 0)], []),
    # the shapes whose scanners were rewritten to be linear (issue 28): same answers as before
    (
        "qwen2-box-tokens-spaced-label-and-point",
        "<|object_ref_start|> mug <|object_ref_end|>\n <|box_start|>(10,20),(30,40)<|box_end|> then "
        "<|box_start|>(50,60)<|box_end|>",
        [(50, 60)],
        [(10, 20, 30, 40)],
    ),
    ("qwen2-unclosed-box-token", "<|box_start|>(10,20),(30,40) <|box_start|>", [(10, 20), (30, 40)], []),
    ("points-tag-spaced-quotes", '<points x1 = " 10" y1= \'20\' alt="cup">cup</points>', [(10, 20)], []),
    ("quoted-prose-then-json", 'He said "look at (1, 2)" and "\n[(7, 8)]', [(7, 8)], []),
]


@pytest.mark.parametrize("name, text, points, boxes", NATIVE_CASES, ids=[c[0] for c in NATIVE_CASES])
def test_broken_native_outputs(name, text, points, boxes):
    answer = get_format("qwen3-vl").parse(text, G1000)
    assert _flat(_got(answer, "points")) == pytest.approx(_flat(points))
    assert _flat(_got(answer, "boxes")) == pytest.approx(_flat(boxes))
    assert len(answer.points) == len(points) and len(answer.boxes) == len(boxes)


def test_labels_pair_with_their_boxes_in_long_objects():
    """``{"label": a, "bbox": A, "label": b, "bbox": B, ...}`` (labels first) and the reverse order."""
    first = "{" + ", ".join(f'"label": "o{i}", "bbox": [{i}, {i}, {i + 1}, {i + 1}]' for i in range(50)) + "}"
    after = "{" + ", ".join(f'"bbox": [{i}, {i}, {i + 1}, {i + 1}], "label": "o{i}"' for i in range(50)) + "}"
    for text in (first, after):
        answer = get_format("qwen3-vl").parse(text, G1000)
        assert answer.labels == tuple(f"o{i}" for i in range(50))
        assert answer.boxes[7] == PixelBox(7.0, 7.0, 8.0, 8.0)


REJECTED = [
    ("qwen3-vl", "", G640, "no point or box"),
    ("qwen3-vl", "I cannot see a cup in this image.", G640, "no point or box"),
    ("qwen3-vl", "[(1011, 5)]", G640, "outside 0..1000"),
    ("qwen3-vl", "[(500, -11)]", G640, "outside 0..1000"),
    ("qwen3-vl", "[NaN, 3]", G640, "not a finite"),
    ("qwen3-vl", "[(5, 5)]", None, "--width"),
    ("qwen3-vl", '[{"bbox_2d": [1098, 1304, 1576, 1900]}]', G640, "another coordinate convention"),
    ("qwen2.5-vl", '[{"point_2d": [5, 5]}]', G640, "--resized-width"),
    ("robobrain2.0", "[(900, 5)]", ABS, "outside 0..644"),
    ("normalized", '{"u": 43, "v": 61}', G640, "outside 0..1"),
    ("robobrain2.5", "<think>the answer is (5, 5)", G640, "never closed"),
]


@pytest.mark.parametrize("name, text, geometry, reason", REJECTED)
def test_rejected_outputs_name_the_problem(name, text, geometry, reason):
    with pytest.raises(FormatParseError) as info:
        get_format(name).parse(text, geometry)
    assert reason in info.value.reason
    assert info.value.format_name == name and info.value.raw == text


def test_resized_pixel_overshoot_is_clipped_and_recorded():
    """QwenLM/Qwen3-VL issue 1035: box [19, 300, 154, 476] on a 364 x 448 input (476 > 448 by 6 %);
    Qwen's maintainers advise clipping. Before: rejected (beyond the 1 % edge tolerance)."""
    geometry = ImageGeometry(728, 896, 364, 448)
    answer = get_format("qwen2.5-vl").parse('[{"bbox_2d": [19, 300, 154, 476], "label": "cup"}]', geometry)
    assert answer.boxes == (PixelBox(38.0, 600.0, 308.0, 896.0),)
    assert answer.clipped == ("box 0: y=476 clipped to 448",)
    assert get_format("qwen2.5-vl").parse("[(100, 200)]", geometry).clipped == ()
    with pytest.raises(FormatParseError, match="outside 0..448"):  # 0-1000 answers on a small input: refused
        get_format("qwen2.5-vl").parse("[(100, 900)]", geometry)


def test_conventions_map_to_stored_pixels():
    assert get_format("qwen3-vl").parse("[(500, 250)]", G640).points == (PixelPoint(320.0, 120.0),)
    assert get_format("robobrain2.5").parse("[(1000, 1000)]", G640).points == (PixelPoint(640.0, 480.0),)
    assert get_format("qwen2.5-vl").parse("[(644, 476)]", ABS).points == (PixelPoint(640.0, 480.0),)
    assert get_format("normalized").parse('{"u": 0.5, "v": 0.25}', G640).points == (PixelPoint(320.0, 120.0),)
    assert PixelPoint(640.0, 480.0).to_index(G640) == (639, 479)


VIEW_CASES = [
    ('{"ID": 2}', 2),
    ('{"id": 1}', 1),
    ('{"view": "2"}', 2),
    ('{"view_id": "view 1"}', 1),
    ("ID: 2", 2),
    ("The best view is ID 0.", 0),
    ("2", 2),
    ("**1**", 1),
    ('```json\n{"view_id": 0}\n```', 0),
    ('{"ID": 2.0}', 2),
    ('<think>ID: 0 looks occluded, {"ID": 0}</think>{"ID": 1}', 1),
    ('Checked {"ID": 0}. Final: {"ID": 2}', 2),
    ('{"ID": "  view  #  2 "}', 2),
    ('ID  is  "1"', 1),
    ("image  id # 2", 2),
    ("ID:\n\n 0", 0),
]


@pytest.mark.parametrize("text, view_id", VIEW_CASES)
def test_view_id_answers(text, view_id):
    choice = get_format("view-id").parse(text, num_views=3)
    assert choice == ViewChoice(view_id, raw=text, answer_text=choice.answer_text)


@pytest.mark.parametrize(
    "text, reason",
    [
        ('{"ID": 3}', "0..2 for K=3"),
        ('{"ID": -1}', "out of range"),
        ('{"ID": true}', "not a view ID"),
        ('{"ID": 2.5}', "not a view ID"),
        ("view 0 or view 2, hard to say", "several views"),
        (" ".join(f"view {i}" for i in range(1000)), r"0, 1, 2, 3, 4, 5, 6, 7, \.\.\. \(1000 in all\)"),
        ("ID " + "9" * 5000, "5000 digits"),
        ("no idea", "no view ID"),
        ("<think>ID: 1", "never closed"),
    ],
)
def test_view_id_rejections(text, reason):
    with pytest.raises(FormatParseError, match=reason):
        get_format("view-id").parse(text, num_views=3)


POSE_CASES = [
    ('{"x": 1.2, "y": -0.4, "theta": 0.5, "arm_reach": 0.6, "arm_lift": 0.8}', (1.2, -0.4, 0.5, 0.6, 0.8)),
    ('{"x": 1, "y": 2}', (1.0, 2.0, None, None, None)),
    ('{"x": "1.5", "y": 2, "theta": null}', (1.5, 2.0, None, None, None)),
    ('{"x": 1, "y": 2, "x": 3}', (3.0, 2.0, None, None, None)),
    ('{"x": 1, "y": 2, "yaw": 0.1, "reach": 0.5, "lift": 0.7}', (1.0, 2.0, 0.1, 0.5, 0.7)),
    (
        '<think>{"x": 9, "y": 9}</think>```json\n{"x": 0.5, "y": 0.1, "theta": -3.1}\n```',
        (0.5, 0.1, -3.1, None, None),
    ),
    ('{"x": 1e-3, "y": -2E+1,}', (0.001, -20.0, None, None, None)),
]


@pytest.mark.parametrize("text, values", POSE_CASES)
def test_base_pose_answers(text, values):
    pose = get_format("base-pose").parse(text)
    assert (pose.x, pose.y, pose.theta, pose.arm_reach, pose.arm_lift) == values


@pytest.mark.parametrize(
    "text, reason",
    [
        ('{"x": NaN, "y": 1}', "not a finite"),
        ('{"x": 1, "y": Infinity}', "not a finite"),
        ('{"x": 1, "y": 2, "theta": -Infinity}', "not a finite"),
        ('{"x": 1, "theta": 0.3}', "no y"),
        ('{"x": 1.25, "y": 0.', "no y"),
        ('{"x": 1, "y": 2, "theta": 90}', "degrees"),
        ('{"x": "near", "y": 2}', "not a number"),
        ("go forward a bit", "no JSON object"),
    ],
)
def test_base_pose_rejections(text, reason):
    with pytest.raises(FormatParseError, match=reason):
        get_format("base-pose").parse(text)


# --- registry-wide contract -------------------------------------------------------------------------

ALLOWED_SCHEMA_KEYS = {
    "type",
    "properties",
    "required",
    "items",
    "minItems",
    "maxItems",
    "pattern",
    "minimum",
    "maximum",
    "enum",
    "additionalProperties",
}


def _schema_keys(schema):
    if isinstance(schema, dict):
        for key, value in schema.items():
            yield key
            children = value.values() if key == "properties" else [value]
            for child in children:
                yield from _schema_keys(child)


def _canonical(fmt):
    """(value, geometry, num_views) of the canonical single answer for a format."""
    if fmt.kind == "view-id":
        return ViewChoice(2), None, 3
    if fmt.kind == "base-pose":
        return BasePoseAnswer(1.25, -0.5, math.pi, 0.6, 0.75), None, None
    answer = GroundingAnswer((PixelPoint(320.0, 120.0),), (), ("cup" if fmt.carries_labels else "",))
    return answer, ABS, None


@pytest.mark.parametrize("name", format_names())
def test_contract_every_format(name):
    fmt = get_format(name)
    assert fmt.name == name and fmt.kind in KINDS and get_format(name.upper()) is fmt
    assert (fmt.convention is None) == (fmt.kind != "grounding")
    instruction = fmt.instruction(num_views=3)
    # our own wording opens "Answer with"; RoboBrain's is its official inference's, verbatim
    opening = "Answer with" if not name.startswith("robobrain") else ("Your answer", "Please provide")
    assert instruction.startswith(opening) and instruction.endswith(".") and "\n" not in instruction
    assert (
        "[(x" in instruction
        or fmt.kind != "grounding"
        or fmt.convention.value != "absolute-resized"
        or "point_2d" in instruction
    )
    value, geometry, num_views = _canonical(fmt)
    grammar = fmt.grammar(num_views=num_views, geometry=geometry)
    assert isinstance(grammar, Grammar) and grammar.kind in ("json_schema", "regex")
    if grammar.kind == "json_schema":
        assert set(_schema_keys(grammar.value)) <= ALLOWED_SCHEMA_KEYS
        json.dumps(grammar.value)
    text = fmt.format_answer(value, geometry)
    parsed = fmt.parse(text, geometry, num_views)
    assert fmt.format_answer(parsed, geometry) == text
    xgrammar = pytest.importorskip("xgrammar")
    compiled = (
        xgrammar.Grammar.from_json_schema(json.dumps(grammar.value))
        if grammar.kind == "json_schema"
        else xgrammar.Grammar.from_regex(grammar.value)
    )
    accepts = getattr(getattr(xgrammar, "testing", None), "_is_grammar_accept_string", None)
    if accepts is not None:  # private helper of xgrammar's own tests; skip the check if it moves
        assert accepts(compiled, text), f"{name}: grammar rejects its own canonical answer {text!r}"


def _grounding_values(fmt):
    sizes = st.integers(1, 4000)

    @st.composite
    def build(draw):
        width, height = draw(sizes), draw(sizes)
        geometry = ImageGeometry(width, height, draw(sizes), draw(sizes))
        u = st.floats(0, width, allow_nan=False)
        v = st.floats(0, height, allow_nan=False)
        points = draw(st.lists(st.builds(PixelPoint, u, v), max_size=3))
        corners = st.tuples(u, u, v, v).map(
            lambda c: PixelBox(min(c[:2]), min(c[2:]), max(c[:2]), max(c[2:]))
        )
        boxes = draw(st.lists(corners, min_size=0 if points else 1, max_size=3))
        alphabet = st.characters(blacklist_characters="<>`\\\"'", blacklist_categories=("Cs", "Cc"))
        label = st.text(alphabet, max_size=12).map(str.strip) if fmt.carries_labels else st.just("")
        labels = tuple(
            draw(st.lists(label, min_size=len(points) + len(boxes), max_size=len(points) + len(boxes)))
        )
        return GroundingAnswer(tuple(points), tuple(boxes), labels), geometry

    return build()


def _unit_tolerance(fmt, geometry):
    """Half a model unit, in pixels, per axis: the rounding a canonical answer may introduce."""
    if fmt.convention is CoordinateConvention.ABSOLUTE_RESIZED:
        return geometry.width / geometry.resized_width / 2, geometry.height / geometry.resized_height / 2
    unit = 1 / 1000 if fmt.convention is CoordinateConvention.NATIVE_1000 else 1e-3
    return geometry.width * unit / 2 + 1e-9, geometry.height * unit / 2 + 1e-9


@pytest.mark.parametrize("name", [n for n in format_names() if get_format(n).kind == "grounding"])
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_contract_grounding_round_trip(name, data):
    fmt = get_format(name)
    answer, geometry = data.draw(_grounding_values(fmt))
    text = fmt.format_answer(answer, geometry)
    parsed = fmt.parse(text, geometry)
    tu, tv = _unit_tolerance(fmt, geometry)
    assert len(parsed.points) == len(answer.points) and len(parsed.boxes) == len(answer.boxes)
    for got, want in zip(parsed.points, answer.points):
        assert abs(got.u - want.u) <= tu + 1e-9 and abs(got.v - want.v) <= tv + 1e-9
    for got, want in zip(parsed.boxes, answer.boxes):
        assert abs(got.u1 - want.u1) <= tu + 1e-9 and abs(got.v2 - want.v2) <= tv + 1e-9
    assert parsed.labels == answer.labels
    assert fmt.format_answer(parsed, geometry) == text  # canonical text is a fixed point


@settings(max_examples=80, deadline=None)
@given(num_views=st.integers(1, 12), data=st.data())
def test_contract_view_id_round_trip(num_views, data):
    fmt = get_format("view-id")
    view_id = data.draw(st.integers(0, num_views - 1))
    assert fmt.parse(fmt.format_answer(ViewChoice(view_id)), num_views=num_views).view_id == view_id


metres = st.floats(-1e6, 1e6, allow_nan=False)
optional = st.none() | st.floats(-10, 10, allow_nan=False)


@settings(max_examples=80, deadline=None)
@given(x=metres, y=metres, theta=st.none() | st.floats(-math.pi, math.pi), reach=optional, lift=optional)
def test_contract_base_pose_round_trip(x, y, theta, reach, lift):
    fmt = get_format("base-pose")
    pose = fmt.parse(fmt.format_answer(BasePoseAnswer(x, y, theta, reach, lift)))
    rounded = [None if v is None else round(v, 3) for v in (x, y, theta, reach, lift)]
    assert [pose.x, pose.y, pose.theta, pose.arm_reach, pose.arm_lift] == rounded


# --- registry, CLI stage, types ---------------------------------------------------------------------


def test_unknown_format_lists_names_and_suggests():
    with pytest.raises(UnknownFormatError) as info:
        get_format("qwen3vl")
    assert info.value.suggestion == "qwen3-vl"
    assert "did you mean 'qwen3-vl'" in str(info.value).lower() and "base-pose" in str(info.value)


def test_cli_parse_run_returns_explicit_dicts():
    result = run(
        ParseConfig("qwen2.5-vl", 640, 480, 644, 476), '[{"bbox_2d": [0, 0, 644, 476], "label": "t"}]'
    )
    assert result == {
        "format": "qwen2.5-vl",
        "kind": "grounding",
        "points": [],
        "boxes": [[0.0, 0.0, 640.0, 480.0]],
        "labels": ["t"],
        "target": [320.0, 240.0],
        "answer_text": '[{"bbox_2d": [0, 0, 644, 476], "label": "t"}]',
        "clipped": [],
    }
    assert run(ParseConfig("view-id", num_views=2), '{"ID": 1}')["view_id"] == 1
    pose = run(ParseConfig("base-pose"), '{"x": 1, "y": 2}')
    assert (pose["kind"], pose["x"], pose["theta"]) == ("base-pose", 1.0, None)
    with pytest.raises(FormatParseError) as info:
        run(ParseConfig("robobrain2.0", 640, 480), "[(1, 2)]")
    assert (
        info.value.to_dict()["format"] == "robobrain2.0"
        and "--resized-width" in info.value.to_dict()["reason"]
    )
    with pytest.raises(ValueError, match="--height"):
        run(ParseConfig("qwen3-vl", width=640), "[(1, 2)]")


def test_try_parse_and_errors_are_plain_values():
    bad = try_parse("qwen3-vl", "nothing here", G640)
    assert not bad.ok and bad.value is None and isinstance(bad.error, FormatParseError)
    assert pickle.loads(pickle.dumps(bad.error)).to_dict() == bad.error.to_dict()
    assert try_parse(get_format("qwen3-vl"), "[(1, 2)]", G1000).value.points == (PixelPoint(1.0, 2.0),)
    assert parse_answer("view-id", "1").view_id == 1


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"width": 0, "height": 1}, "width"),
        ({"width": 2, "height": 1.5}, "height"),
        ({"width": 2, "height": 2, "resized_width": 4}, "resized_height"),
    ],
)
def test_image_geometry_names_bad_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ImageGeometry(**kwargs)


def test_format_answer_refuses_pixels_outside_the_image():
    with pytest.raises(ValueError, match="outside the image"):
        get_format("qwen3-vl").format_answer(PixelPoint(700.0, 10.0), G640)
    with pytest.raises(ValueError, match="resized"):
        get_format("qwen2.5-vl").format_answer(PixelPoint(7.0, 10.0), G640)
    assert get_format("robobrain2.0").format_answer(PixelBox(0, 0, 640, 480), ABS) == "[0, 0, 644, 476]"

"""Find the points and boxes in an answer text, in model units, whatever shape the model chose.

All grounding formats share this: models of one family drift between shapes (RoboBrain 2.0 is asked
for ``[[x, y]]`` and answers ``[(x, y)]``; Qwen answers ``bbox`` for ``bbox_2d`` when the prompt said
so), and the *coordinate convention*, not the shape, is what differs between formats. Recognised:

- lists and tuples of 2 numbers (point) or 4 (box), at top level, nested in lists, or under a
  coordinate key in an object (``point_2d``, ``bbox_2d``, ``bbox``, ``point``, ``coordinate(s)``,
  ``result``, ``position``, ... and any key containing ``box``/``point``/``coord``); ``(x, y, d)``
  tuples (RoboBrain 2.5 / RoboTracer traces) count as points and drop the depth;
- objects with numeric ``x, y`` / ``x1, y1, x2, y2`` (or ``u, v``) keys;
- Qwen2-VL special tokens ``<|box_start|>(x1,y1),(x2,y2)<|box_end|>``, ``<points x1=".." y1="..">``
  tags, and as a last resort plain ``x1,y1,x2,y2 label`` lines.

Numbers under other keys (``img_idx``, ``size``) are not coordinates. Labels come from ``label``-like
keys of the same object. When prose separates several coordinate-bearing structures (a model that
reasons before answering, without ``<think>`` tags), only the last is the answer. Items are returned
in text order.
"""

from __future__ import annotations

import bisect
import dataclasses
import re
from dataclasses import dataclass
from typing import Any

from .lenient_json import JsonArray, JsonObject, as_number, scan_values
from .text_cleanup import blank_spans, preferred_regions

# fmt: off
_COORDINATE_KEYS = frozenset((
    "point_2d", "bbox_2d", "box_2d", "point", "points", "bbox", "bboxes", "box", "boxes", "coordinate",
    "coordinates", "coord", "coords", "result", "results", "position", "positions", "location", "pos", "xy",
    "answer", "affordance", "trajectory", "keypoint", "keypoints", "target", "pixel", "center", "centre",
))
_COORDINATE_KEY_PARTS = ("box", "point", "coord")
_LABEL_KEYS = frozenset((
    "label", "name", "names", "object_name", "object", "name_en", "text_content", "text", "description",
    "category", "class", "class_name", "alt", "caption", "title", "ref", "object_ref",
))
# fmt: on
_DICT_POINT_KEYS = (("x", "y"), ("u", "v"))
_DICT_BOX_KEYS = (("x1", "y1", "x2", "y2"), ("u1", "v1", "u2", "v2"))

_SEPARATORS_ONLY = re.compile(r"[\s,;]*(?:(?:and|&)[\s,;]*)?")
_NUM = r"[-+]?\d+(?:\.\d+)?"
_BOX_START, _BOX_END = "<|box_start|>", "<|box_end|>"
_REF_START, _REF_END = "<|object_ref_start|>", "<|object_ref_end|>"
_TRAILING_SPACE = re.compile(r"\s*\Z")
_XML_POINTS = re.compile(r"<\s*points?\b(?P<attrs>[^<>]*)>", re.IGNORECASE)
# One whitespace run per gap: "\s*[\"']?\s*" would try every split of a long run of spaces.
_XML_COORD = re.compile(
    rf"\b(?P<axis>[xy])(?P<index>\d*)\s*=\s*(?:[\"']\s*)?(?P<value>{_NUM})", re.IGNORECASE
)
_XML_ALT = re.compile(r"\balt\s*=\s*\"(?P<alt>[^\"]*)\"", re.IGNORECASE)
_PLAIN_BOX_LINE = re.compile(
    rf"^[ \t]*({_NUM})\s*,\s*({_NUM})\s*,\s*({_NUM})\s*,\s*({_NUM})(?P<label>[^\n]*)$", re.MULTILINE
)


@dataclass(frozen=True)
class RawItem:
    """A point ``(x, y)`` or box ``(x1, y1, x2, y2)`` in the model's units, as written."""

    kind: str  # "point" | "box"
    values: tuple[float, ...]
    label: str
    offset: int


def extract_items(answer: str) -> list[RawItem]:
    """All points and boxes in ``answer`` (reasoning already removed), in text order.

    Fenced blocks and ``<tool_call>`` bodies are read first; prose outside them only if they hold
    nothing, so numbers in a sentence around a JSON answer are not taken for coordinates. Of several
    structures separated by prose, the last run wins (see ``_last_run``).
    """
    special, spans = _special_forms(answer)
    text = blank_spans(answer, spans)
    regions = preferred_regions(text)
    items = _last_run([node for offset, region in regions for node in scan_values(region, offset)], text)
    if not items:
        items = _last_run(scan_values(text), text)
    if not items and not special:
        items = _plain_text_boxes(text)
    unique = {(item.offset, item.kind, item.values): item for item in special + items}
    return sorted(unique.values(), key=lambda item: item.offset)


def _last_run(nodes: list[JsonObject | JsonArray], text: str) -> list[RawItem]:
    """Items of the last run of coordinate-bearing nodes that only separators (``,`` ``and``) divide.

    Prompts that ask the model to reason first and answer "on the last line" get prose with
    candidate coordinates before the answer; the answer is the last run. ``(1, 2), (3, 4) and
    (5, 6)`` is one run, so point lists written as bare tuples stay whole.
    """
    runs: list[list[RawItem]] = []
    previous_end: int | None = None
    for node in nodes:
        found: list[RawItem] = []
        _walk(node, counted=True, out=found)
        if not found:
            continue
        if previous_end is not None and _SEPARATORS_ONLY.fullmatch(text, previous_end, node.start):
            runs[-1].extend(found)
        else:
            runs.append(found)
        previous_end = node.end
    return runs[-1] if runs else []


def _leaf(array: JsonArray) -> tuple[str, tuple[float, ...]] | str | None:
    """``(kind, values)`` for a coordinate list, ``"skip"`` for other number lists, ``None`` otherwise."""
    values = [as_number(item) for item in array.items]
    if any(value is None for value in values):
        return None
    if not array.complete:
        return "skip"  # cut off by the end of the text: its last number may be partial
    if len(values) == 2:
        return "point", tuple(values)
    if len(values) == 4:
        return "box", tuple(values)
    if len(values) == 3 and array.is_tuple:
        return "point", tuple(values[:2])
    return "skip"


def _walk(node: Any, counted: bool, out: list[RawItem]) -> None:
    """Collect items under ``node``; ``counted`` says whether bare number lists here are coordinates."""
    if isinstance(node, JsonObject):
        _walk_object(node, out)
        return
    if not isinstance(node, JsonArray):
        return
    leaf = _leaf(node)
    if isinstance(leaf, tuple):
        if counted:
            out.append(RawItem(leaf[0], leaf[1], "", node.start))
        return
    if leaf is None:
        for child in node.items:
            _walk(child, counted, out)


def _is_coordinate_key(key: str) -> bool:
    return key in _COORDINATE_KEYS or any(part in key for part in _COORDINATE_KEY_PARTS)


def _is_label_key(key: str) -> bool:
    return key in _LABEL_KEYS or key.endswith(("label", "_name"))


def _label_text(value: Any) -> str | None:
    if isinstance(value, str):
        return value.strip()
    if isinstance(value, JsonObject):  # {"names": {"zh": ..., "en": ...}}: prefer English
        strings = [(key, text) for key, text in value.pairs if isinstance(text, str)]
        for key, text in strings:
            if key and key.lower() == "en":
                return text.strip()
        return strings[0][1].strip() if strings else None
    return None


def _corner_pair(value: Any) -> tuple[float, ...] | None:
    """``[[x1, y1], [x2, y2]]`` under a box key is one box, not two points."""
    if not (isinstance(value, JsonArray) and len(value.items) == 2):
        return None
    corners = [_leaf(item) if isinstance(item, JsonArray) else None for item in value.items]
    if all(isinstance(c, tuple) and c[0] == "point" for c in corners):
        return corners[0][1] + corners[1][1]
    return None


def _dict_coordinates(obj: JsonObject) -> tuple[int, RawItem] | None:
    numbers: dict[str, tuple[int, float]] = {}
    for index, (key, value) in enumerate(obj.pairs):
        number = as_number(value) if key is not None and not isinstance(value, str) else None
        if number is not None:
            numbers[key.strip().lower()] = (index, number)
    for kind, key_sets in (("box", _DICT_BOX_KEYS), ("point", _DICT_POINT_KEYS)):
        for keys in key_sets:
            if all(key in numbers for key in keys):
                index = min(numbers[key][0] for key in keys)
                return index, RawItem(kind, tuple(numbers[key][1] for key in keys), "", obj.start)
    return None


def _walk_object(obj: JsonObject, out: list[RawItem]) -> None:
    entries: list[tuple[int, list[RawItem]]] = []
    labels: list[tuple[int, str]] = []
    dict_item = _dict_coordinates(obj)
    if dict_item is not None:
        entries.append((dict_item[0], [dict_item[1]]))
    for index, (key, value) in enumerate(obj.pairs):
        name = key.strip().lower() if key is not None else None
        if name is not None and _is_label_key(name):
            text = _label_text(value)
            if text is not None:
                labels.append((index, text))
            if isinstance(value, (JsonArray, JsonObject)):  # {"object": {"name": .., "bbox": ..}}
                _walk(value, counted=False, out=out)
        elif name is not None and _is_coordinate_key(name) and isinstance(value, (JsonArray, JsonObject)):
            corners = _corner_pair(value) if "box" in name else None
            found = [RawItem("box", corners, "", value.start)] if corners else []
            if not found:
                _walk(value, counted=True, out=found)
            if found:
                entries.append((index, found))
        elif isinstance(value, (JsonArray, JsonObject)):
            _walk(value, counted=name is None, out=out)  # nested objects still count; bare numbers not
    entries.sort(key=lambda entry: entry[0])
    labels_first = bool(labels) and bool(entries) and labels[0][0] < entries[0][0]
    label_positions = [at for at, _ in labels]  # ascending: pairs are enumerated in order
    for index, found in entries:
        if labels_first:  # {"object_name": a, "bbox": A, "object_name": b, "bbox": B}
            label = labels[bisect.bisect_left(label_positions, index) - 1][1]
        else:  # {"bbox_2d": A, "label": a}
            following = bisect.bisect_right(label_positions, index)
            label = labels[following][1] if following < len(labels) else ""
        out.extend(item if item.label else dataclasses.replace(item, label=label) for item in found)


def _special_forms(answer: str) -> tuple[list[RawItem], list[tuple[int, int]]]:
    """Qwen2-VL box tokens and ``<points>`` tags, and the spans to blank before the JSON scan."""
    items: list[RawItem] = []
    spans: list[tuple[int, int]] = []
    for start, end, label, body in _qwen2_boxes(answer):
        numbers = [float(n) for n in re.findall(_NUM, body)]
        for i in range(0, len(numbers) - len(numbers) % 4, 4):
            items.append(RawItem("box", tuple(numbers[i : i + 4]), label, start))
        if len(numbers) == 2:
            items.append(RawItem("point", tuple(numbers), label, start))
        spans.append((start, end))
    spans += _delimited_spans(answer, _REF_START, _REF_END)
    for match in _XML_POINTS.finditer(answer):
        coords: dict[tuple[str, str], float] = {}
        for coord in _XML_COORD.finditer(match.group("attrs")):
            coords[(coord.group("axis").lower(), coord.group("index"))] = float(coord.group("value"))
        alt = _XML_ALT.search(match.group("attrs"))
        for axis, index in sorted(coords):
            if axis == "x" and ("y", index) in coords:
                values = (coords[("x", index)], coords[("y", index)])
                items.append(RawItem("point", values, alt.group("alt").strip() if alt else "", match.start()))
        spans.append(match.span())
    return items, spans


def _delimited_spans(text: str, opening: str, closing: str) -> list[tuple[int, int]]:
    """``(start, end)`` of each ``opening ... closing`` (shortest, non-overlapping), by ``str.find``.

    A regex ``opening.*?closing`` rescans to the end of the text from every unclosed opening, which
    is quadratic in a text of openings; here each character is passed once.
    """
    spans = []
    position = 0
    while (start := text.find(opening, position)) != -1:
        end = text.find(closing, start + len(opening))
        if end == -1:
            break  # no closing after this opening, so none after any later one either
        position = end + len(closing)
        spans.append((start, position))
    return spans


def _qwen2_boxes(answer: str) -> list[tuple[int, int, str, str]]:
    """``(start, end, label, body)`` of each ``[<|object_ref_start|>label<|object_ref_end|>]
    <|box_start|>body<|box_end|>``; ``start`` is the label's when the box has one."""
    boxes = []
    refs = _delimited_spans(answer, _REF_START, _REF_END)
    ref_ends = [end for _, end in refs]
    previous_end = 0
    for start, end in _delimited_spans(answer, _BOX_START, _BOX_END):
        body = answer[start + len(_BOX_START) : end - len(_BOX_END)]
        label = ""
        index = bisect.bisect_right(ref_ends, start) - 1  # the last ref ending before this box
        if index >= 0 and refs[index][0] >= previous_end:
            ref_start, ref_end = refs[index]
            if _TRAILING_SPACE.match(answer, ref_end, start):  # only whitespace between ref and box
                label = answer[ref_start + len(_REF_START) : ref_end - len(_REF_END)].strip()
                start = ref_start
        boxes.append((start, end, label, body))
        previous_end = end
    return boxes


def _plain_text_boxes(text: str) -> list[RawItem]:
    """``x1,y1,x2,y2 label`` lines (Qwen2.5-VL's plain-text detection prompt)."""
    items = []
    for match in _PLAIN_BOX_LINE.finditer(text):
        if match.end(4) >= len(text):  # the last number touches the end: it may be cut off
            continue
        values = tuple(float(match.group(i)) for i in range(1, 5))
        items.append(RawItem("box", values, match.group("label").strip(), match.start()))
    return items

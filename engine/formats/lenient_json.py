"""A tolerant scanner for the JSON-ish text models write, that knows what the text cut off.

Why not ``json`` or ``json_repair``: real answers break strict JSON (trailing commas, a stray ``{``,
duplicate keys in one object, Python tuples ``[(x, y)]``, prose around the JSON), and truncated
answers must lose their *incomplete* last item rather than have it completed: ``json_repair``
turns ``[581, 587, 655, 65`` (cut off at ``max_new_tokens``) into a box with ``y2 = 65`` and keeps only
the last of duplicate keys. This scanner instead

- returns every top-level ``{...}``, ``[...]`` and ``(...)`` in the text, skipping prose between them;
- keeps objects as ordered ``(key, value)`` pairs, duplicates included;
- accepts single quotes, bare words as keys, ``=`` for ``:``, missing or extra commas, ``True`` /
  ``None`` / ``NaN`` / ``Infinity``, and a value without a key inside an object (a stray ``{``);
- marks a container ``complete=False`` when the text ended inside it and drops the scalar that was
  being read at the end of the text (a number cut mid-way is not a number).

Nesting deeper than ``MAX_DEPTH`` is flattened rather than recursed into, so no input can exhaust
the stack; the scan is linear in the text length (``parse_bench`` measures it on adversarial texts).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

MAX_DEPTH = 48

_NUMBER = re.compile(r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?")
_NEGATIVE_INFINITY = re.compile(r"-(?:Infinity|inf)(?![A-Za-z0-9_])", re.IGNORECASE)
_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_SPACE_AND_SEPARATORS = re.compile(r"[\s,;]*")
_SPACE = re.compile(r"\s*")
_STRING_RUN = {'"': re.compile(r'[^"\\]*'), "'": re.compile(r"[^'\\]*")}
_WORDS: dict[str, Any] = {
    "true": True,
    "false": False,
    "null": None,
    "none": None,
    "nan": math.nan,
    "infinity": math.inf,
    "inf": math.inf,
}
_ESCAPES = {"n": "\n", "t": "\t", "r": "\r", "b": "\b", "f": "\f", "/": "/", "\\": "\\", '"': '"', "'": "'"}
_CLOSER = {"{": "}", "[": "]", "(": ")"}


@dataclass(frozen=True)
class JsonObject:
    """An object as ordered ``(key, value)`` pairs; ``key`` is ``None`` for a value with no key."""

    pairs: tuple[tuple[str | None, Any], ...]
    start: int
    end: int
    complete: bool


@dataclass(frozen=True)
class JsonArray:
    """A list (``[...]``) or tuple (``(...)``); ``start``/``end`` delimit it in the scanned text."""

    items: tuple[Any, ...]
    start: int
    end: int
    complete: bool
    is_tuple: bool = False


_TRUNCATED = object()  # the text ended while a value was being read
_NOTHING = object()  # no value here (junk character consumed, or a closer left for the caller)


class _Scanner:
    def __init__(self, text: str, offset: int) -> None:
        self.text = text
        self.n = len(text)
        self.pos = 0
        self.offset = offset

    def end(self) -> int:
        return self.offset + self.pos

    def top_level(self) -> list[JsonObject | JsonArray]:
        nodes: list[JsonObject | JsonArray] = []
        text = self.text
        newline = -1  # the first newline at or after pos + 1 (n when none): found once per line
        while self.pos < self.n:
            ch = text[self.pos]
            if ch in _CLOSER:
                node = self.container(0)
                if isinstance(node, (JsonObject, JsonArray)):
                    nodes.append(node)
            elif ch == '"':  # a quoted phrase in prose: skip it if it closes on the same line
                if newline <= self.pos:
                    found = text.find("\n", self.pos + 1)
                    newline = self.n if found == -1 else found
                end = text.find('"', self.pos + 1, newline)  # searching past the line would be quadratic
                self.pos = end + 1 if end != -1 else self.pos + 1
            else:
                self.pos += 1
        return nodes

    def container(self, depth: int) -> Any:
        opener = self.text[self.pos]
        start = self.offset + self.pos
        self.pos += 1
        if depth >= MAX_DEPTH:  # flatten: its contents become siblings in the parent
            return _NOTHING
        if opener == "{":
            return self.object_body(start, depth)
        return self.sequence_body(start, depth, _CLOSER[opener], opener == "(")

    def sequence_body(self, start: int, depth: int, closer: str, is_tuple: bool) -> JsonArray:
        items: list[Any] = []
        while True:
            self.pos = _SPACE_AND_SEPARATORS.match(self.text, self.pos).end()
            if self.pos >= self.n:
                return JsonArray(tuple(items), start, self.end(), False, is_tuple)
            ch = self.text[self.pos]
            if ch == closer:
                self.pos += 1
                return JsonArray(tuple(items), start, self.end(), True, is_tuple)
            if ch in "]})":  # mismatched closer: end here and let an enclosing container take it
                return JsonArray(tuple(items), start, self.end(), True, is_tuple)
            value = self.value(depth + 1)
            if value is _TRUNCATED:
                return JsonArray(tuple(items), start, self.end(), False, is_tuple)
            if value is not _NOTHING:
                items.append(value)

    def object_body(self, start: int, depth: int) -> JsonObject:
        pairs: list[tuple[str | None, Any]] = []
        text = self.text
        while True:
            self.pos = _SPACE_AND_SEPARATORS.match(text, self.pos).end()
            if self.pos >= self.n:
                return JsonObject(tuple(pairs), start, self.end(), False)
            ch = text[self.pos]
            if ch == "}":
                self.pos += 1
                return JsonObject(tuple(pairs), start, self.end(), True)
            if ch in "])":
                return JsonObject(tuple(pairs), start, self.end(), True)
            if ch in _CLOSER:  # a value where a key belongs (a stray "{" line): keep it keyless
                value = self.container(depth + 1)
                if value is not _NOTHING:
                    pairs.append((None, value))
                continue
            key = self.key()
            if key is _TRUNCATED:
                return JsonObject(tuple(pairs), start, self.end(), False)
            if key is _NOTHING:
                continue
            self.pos = _SPACE.match(text, self.pos).end()
            if self.pos >= self.n:
                return JsonObject(tuple(pairs), start, self.end(), False)
            if text[self.pos] not in ":=":
                pairs.append((None, key))
                continue
            self.pos += 1
            value = self.value(depth + 1)
            if value is _TRUNCATED:
                return JsonObject(tuple(pairs), start, self.end(), False)
            if value is not _NOTHING:
                pairs.append((key, value))

    def key(self) -> Any:
        ch = self.text[self.pos]
        if ch in _STRING_RUN:
            return self.string()
        match = _WORD.match(self.text, self.pos) or _NUMBER.match(self.text, self.pos)
        if match is None:
            self.pos += 1
            return _NOTHING
        self.pos = match.end()
        return _TRUNCATED if self.pos >= self.n else match.group()

    def value(self, depth: int) -> Any:
        text = self.text
        self.pos = _SPACE.match(text, self.pos).end()
        if self.pos >= self.n:
            return _TRUNCATED
        ch = text[self.pos]
        if ch in _CLOSER:
            return self.container(depth)
        if ch in "]})":
            return _NOTHING
        if ch in _STRING_RUN:
            return self.string()
        match = _NEGATIVE_INFINITY.match(text, self.pos)
        if match is not None:
            self.pos = match.end()
            return _TRUNCATED if self.pos >= self.n else -math.inf
        match = _NUMBER.match(text, self.pos)
        if match is not None:
            self.pos = match.end()
            if self.pos >= self.n:
                return _TRUNCATED
            literal = match.group()
            if len(literal) > 40 or any(c in literal for c in ".eE"):  # int() refuses > 4300 digits
                return float(literal)
            return int(literal)
        match = _WORD.match(text, self.pos)
        if match is not None:
            self.pos = match.end()
            if self.pos >= self.n:
                return _TRUNCATED
            word = match.group()
            return _WORDS.get(word.lower(), word)
        self.pos += 1
        return _NOTHING

    def string(self) -> Any:
        text = self.text
        quote = text[self.pos]
        run = _STRING_RUN[quote]
        self.pos += 1
        parts: list[str] = []
        while self.pos < self.n:
            end = run.match(text, self.pos).end()
            parts.append(text[self.pos : end])
            self.pos = end
            if self.pos >= self.n:
                break
            if text[self.pos] == quote:
                self.pos += 1
                return "".join(parts)
            escape = text[self.pos + 1 : self.pos + 2]  # text[pos] is a backslash
            if escape == "u" and re.fullmatch(r"[0-9A-Fa-f]{4}", text[self.pos + 2 : self.pos + 6]):
                parts.append(chr(int(text[self.pos + 2 : self.pos + 6], 16)))
                self.pos += 6
            else:
                parts.append(_ESCAPES.get(escape, escape))
                self.pos += 2
        self.pos = self.n
        return _TRUNCATED


def scan_values(text: str, offset: int = 0) -> list[JsonObject | JsonArray]:
    """Every top-level object, list and tuple in ``text``, in order; prose between them is skipped.

    ``offset`` is added to each node's ``start`` (for scanning a region of a larger text).
    """
    return _Scanner(text, offset).top_level()


def iter_objects(nodes: list[Any] | tuple[Any, ...]) -> Iterator[JsonObject]:
    """Every object in ``nodes`` and nested inside them, depth first, in text order."""
    for node in nodes:
        if isinstance(node, JsonObject):
            yield node
            yield from iter_objects([value for _, value in node.pairs])
        elif isinstance(node, JsonArray):
            yield from iter_objects(node.items)


def as_number(value: Any) -> float | None:
    """``value`` as a float if it is a number or a numeric string (``"284"``), else ``None``.

    Booleans are not numbers here, although Python says they are ints.
    """
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        try:
            return float(value)
        except OverflowError:  # an int too large for a float
            return math.inf if value > 0 else -math.inf
    if isinstance(value, str):
        stripped = value.strip()
        if _NUMBER.fullmatch(stripped):
            return float(stripped)
        if stripped.lower() in ("nan", "inf", "infinity", "-inf", "-infinity"):
            return float(stripped)
    return None

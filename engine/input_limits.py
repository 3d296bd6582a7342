"""Input limits shared by every reader of user data (episode folders, ``make_episode``, dataset manifests).

Why limits at all: every one of these inputs reaches something that scales with it (a PNG decoder,
a tokenizer, a 4x4 solve, a recursive JSON parser), and an unchecked extreme (an 8000 x 8000 view,
a 1 MB object name, ``fx`` of 1e400, JSON nested 100,000 deep) turns into minutes of work, a
library traceback or a confident nonsense goal instead of a one-line refusal. The limits are far
above any real robot's input; each is a named constant so a refusal can quote it.

The checks return a problem as text (or ``None``), like ``geometry.frames.rigid_transform_problem``,
so each caller wraps it in its own typed error naming its own file and field; only
:func:`read_bounded_json` raises (:class:`JsonLimitError`, a ``ValueError`` without the path).
"""

from __future__ import annotations

import json
import math
import numbers
import unicodedata
from pathlib import Path
from typing import Any

import numpy as np

# Images: a 4K camera (3840 x 2160) passes; the vision tower downsizes to ~1 Mpx anyway.
MAX_IMAGE_SIDE_PX = 4096
MAX_IMAGE_PIXELS = 4096 * 4096
# Views per episode: the pipeline's prompts put every view in one request.
MAX_VIEWS = 64
# Free text: names are a few words ("red mug", "kitchen counter"); an instruction is a sentence or two.
MAX_NAME_CHARS = 200
MAX_INSTRUCTION_CHARS = 2000
# episode.json holds K views of ~600 bytes each plus a small ``extras``; nesting depth is about 5.
MAX_EPISODE_JSON_BYTES = 1 << 20
MAX_JSON_DEPTH = 32
# Numbers: focal lengths in pixels, positions in metres, angles in radians. 1e6 px is a 0.2 degree
# field of view on the largest image; 1e5 m is 100 km of map.
MAX_FOCAL_PX = 1e6
MAX_ABS_POSE_VALUE = 1e5

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_KNOWN_MAGIC = {
    b"\xff\xd8\xff": "JPEG",
    b"GIF8": "GIF",
    b"BM": "BMP",
    b"RIFF": "RIFF/WebP",
    b"II*\x00": "TIFF",
    b"MM\x00*": "TIFF",
    b"\x93NUMPY": ".npy",
}
# Control characters (Cc), lone surrogates (Cs) and the line/paragraph separators: none belongs in a name.
_BAD_CATEGORIES = {"Cc", "Cs", "Zl", "Zp"}


class JsonLimitError(ValueError):
    """A JSON file is too big, too deep, not UTF-8 or not JSON; the message says which (no path)."""


def image_size_problem(width: int, height: int) -> str | None:
    """Why a ``width`` x ``height`` image is refused (``MAX_IMAGE_SIDE_PX``, ``MAX_IMAGE_PIXELS``), or ``None``."""
    if width < 1 or height < 1:
        return f"is {width}x{height} (W x H): an image needs at least one pixel"
    if max(width, height) > MAX_IMAGE_SIDE_PX or width * height > MAX_IMAGE_PIXELS:
        return (
            f"is {width}x{height} (W x H), over the limit of {MAX_IMAGE_SIDE_PX} px a side and "
            f"{MAX_IMAGE_PIXELS / 1e6:.1f} Mpx; resize it (the model sees about 1 Mpx anyway)"
        )
    return None


def png_header_problem(head: bytes) -> tuple[str | None, tuple[int, int] | None]:
    """Check the first 24 bytes of a file meant to be a PNG: ``(problem, (width, height))``.

    Reads the signature and the IHDR chunk only, so an oversize or non-PNG file is refused before
    any pixel is decoded.
    """
    if not head.startswith(PNG_SIGNATURE):
        kind = next((name for magic, name in _KNOWN_MAGIC.items() if head.startswith(magic)), None)
        what = f"{kind} data" if kind else f"not PNG data (starts {head[:8]!r})"
        return f"is {what}; the file must be a PNG (signature {PNG_SIGNATURE!r})", None
    if len(head) < 24 or head[12:16] != b"IHDR":
        return "is a truncated PNG (no IHDR chunk after the signature)", None
    width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    return image_size_problem(width, height), (width, height)


def text_problem(value: Any, max_chars: int, *, allow_newlines: bool = False) -> str | None:
    """Why ``value`` is not acceptable free text (a name, an instruction), or ``None``.

    Refused: not a string, longer than ``max_chars``, or holding a control character, a lone
    surrogate (which no tokenizer can encode) or a line separator; tab and newline only where
    ``allow_newlines``. The offending character is named by its code point and position.
    """
    if not isinstance(value, str):
        return f"must be a string, got {type(value).__name__} {short_repr(value)}"
    if len(value) > max_chars:
        return f"is {len(value)} characters long, over the limit of {max_chars}: {short_repr(value)}"
    for position, char in enumerate(value):
        if allow_newlines and char in "\n\t":
            continue
        category = unicodedata.category(char)
        if category in _BAD_CATEGORIES:
            kind = "lone surrogate" if category == "Cs" else "control character"
            return f"holds a {kind} U+{ord(char):04X} at position {position}: {short_repr(value)}"
    return None


def number_problem(value: Any, limit: float, *, positive: bool = False) -> str | None:
    """Why ``value`` is not a finite real number with ``|value| <= limit`` (``> 0`` if ``positive``), or ``None``.

    Checks the magnitude before any conversion to float, so a 400-digit integer from JSON is refused
    instead of raising ``OverflowError``; strings and booleans are not numbers here.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return f"must be a number, got {type(value).__name__} {short_repr(value)}"
    if isinstance(value, numbers.Integral):
        if abs(int(value)) > limit:
            return f"{short_repr(value)} is beyond the limit of {limit:g}"
        return "must be > 0" if positive and value <= 0 else None
    number = float(value)
    if not math.isfinite(number):
        return f"must be finite (not NaN or inf), got {number!r}"
    if abs(number) > limit:
        return f"{number:g} is beyond the limit of {limit:g}"
    if positive and number <= 0:
        return f"must be > 0, got {number:g}"
    return None


def numeric_array_problem(value: Any, shape: tuple[int, ...], limit: float) -> str | None:
    """Why ``value`` is not an array of ``shape`` real, finite numbers within ``limit``, or ``None``.

    Lists are walked element by element (numpy would read ``"1.0"`` as 1.0 and a huge integer as an
    ``OverflowError``); arrays must have a bool-free numeric dtype.
    """
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            return f"must hold numbers, got an array of dtype {value.dtype}"
        if value.shape != shape:
            return f"has shape {value.shape}, expected {shape}"
        array = value.astype(np.float64)
        if not np.all(np.isfinite(array)):
            return "contains NaN or inf"
        return None if np.all(np.abs(array) <= limit) else f"has a value beyond the limit of {limit:g}"
    return _nested_problem(value, shape, limit, "")


def _nested_problem(value: Any, shape: tuple[int, ...], limit: float, index: str) -> str | None:
    if not shape:
        problem = number_problem(value, limit)
        return f"entry {index}: {problem}" if problem else None
    if not isinstance(value, (list, tuple)) or len(value) != shape[0]:
        got = f"{len(value)} entries" if isinstance(value, (list, tuple)) else short_repr(value)
        return f"{'entry ' + index if index else 'value'} must be a list of {shape[0]}, got {got}"
    for i, item in enumerate(value):
        problem = _nested_problem(item, shape[1:], limit, f"{index}[{i}]")
        if problem:
            return problem
    return None


def json_depth(value: Any) -> int:
    """How deep parsed JSON ``value`` nests (a scalar is 0, ``[]`` is 1), walked without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            item = list(item.values())
        if isinstance(item, list):
            deepest = max(deepest, depth + 1)
            stack.extend((child, depth + 1) for child in item if isinstance(child, (list, dict)))
    return deepest


def read_bounded_json(path: str | Path, *, max_bytes: int, max_depth: int = MAX_JSON_DEPTH) -> Any:
    """``json.loads`` of a UTF-8 file no larger than ``max_bytes`` and nested no deeper than ``max_depth``.

    Raises :class:`JsonLimitError` (no path in it: the caller names the file). The size is read from
    the file system before the file is; the parser's own recursion limit (about 1000 levels, hit in
    microseconds however deep the file goes) bounds the nesting while parsing, and ``max_depth``
    is checked on the result.
    """
    path = Path(path)
    size = path.stat().st_size
    if size > max_bytes:
        raise JsonLimitError(f"is {size:,} bytes, over the limit of {max_bytes:,}")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise JsonLimitError(f"is not UTF-8 text: {exc}") from None
    try:
        value = json.loads(text)
    except RecursionError:
        raise JsonLimitError(f"nests too deep to parse, over the limit of {max_depth} levels") from None
    except ValueError as exc:  # JSONDecodeError, and ints over Python's 4300-digit conversion limit
        raise JsonLimitError(f"is not valid JSON: {str(exc)[:200]}") from None
    depth = json_depth(value)
    if depth > max_depth:
        raise JsonLimitError(f"nests {depth} levels deep, over the limit of {max_depth}")
    return value


def short_repr(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to about ``limit`` characters, saying how long it was (for error messages)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"

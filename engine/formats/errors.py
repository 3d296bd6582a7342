"""The errors of ``engine.formats``.

A malformed model answer is an expected outcome, not a crash: parse functions raise only
``FormatParseError``, which carries the format, a reason a person can act on and the raw text, and
turns into JSON for the pipeline's per-stage record and the CLI's stderr. ``AnswerRejected`` is the
reason-only form the helpers raise; the format object adds its name and the raw text.

Messages stay short whatever the input: a model can write a megabyte, and the message goes to a
terminal, a JSON record and (``stage_asker``) back into the retry prompt. ``excerpt`` quotes at most
``EXCERPT_CHARS`` of a text; reasons are cut at ``MAX_REASON_CHARS``; ``raw`` keeps the full text.
"""

from __future__ import annotations

from typing import Any

from unilm_nav.errors import UserError

EXCERPT_CHARS = 200
"""How many characters of a model's text (or of a value read from it) a message quotes."""
MAX_REASON_CHARS = 400
"""The longest reason a parse error carries; longer ones (a bug quoting a huge value) are cut."""


def excerpt(value: object, limit: int = EXCERPT_CHARS) -> str:
    """``repr`` of ``value`` (a str is quoted) in at most ``limit`` characters plus a short suffix.

    ``excerpt("x" * 10**6)`` is ``'xxx... (1000000 characters)``: enough to recognise the text, never
    the megabyte itself. The limit holds after escaping (``repr`` writes one odd character as up to
    10), and non-strings (a scanned list) are cut the same way.
    """
    text = value if isinstance(value, str) else repr(value)
    shown = repr(text[:limit]) if isinstance(value, str) else text[:limit]
    if len(text) <= limit and len(shown) <= limit + 2:
        return shown
    return shown[:limit] + f"... ({len(text)} characters)"


def shorten(text: str, limit: int = 40) -> str:
    """``text`` unquoted, cut to ``limit`` characters with ``...`` (for keys and names in a reason)."""
    return text if len(text) <= limit else text[: max(limit - 3, 0)] + "..."


def _bounded(reason: str) -> str:
    reason = str(reason)
    if len(reason) <= MAX_REASON_CHARS:
        return reason
    return reason[: MAX_REASON_CHARS - 3] + f"... ({len(reason)} characters)"


class AnswerRejected(UserError, ValueError):
    """Raised by helpers (conventions, extraction) with only a reason; formats wrap it."""

    def __init__(self, reason: str) -> None:
        reason = _bounded(reason)
        super().__init__(reason)
        self.reason = reason

    def __reduce__(self):  # keep picklable for worker processes
        return (type(self), (self.reason,))


class FormatParseError(UserError, ValueError):
    """A model answer that the named format could not read.

    ``format_name`` is the registry key (``qwen3-vl``, ``view-id``, ...), ``reason`` says what was
    wrong and, where it helps, what was expected (at most ``MAX_REASON_CHARS``); ``raw`` is the full
    model text, of which the message and ``to_dict`` quote only an ``excerpt``.
    """

    def __init__(self, format_name: str, reason: str, raw: str) -> None:
        reason = _bounded(reason)
        super().__init__(f"{format_name}: {reason} (answer: {excerpt(raw)})")
        self.format_name = format_name
        self.reason = reason
        self.raw = raw

    def __reduce__(self):  # exceptions with custom __init__ do not pickle by default
        return (type(self), (self.format_name, self.reason, self.raw))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able and bounded: ``raw`` is the text itself up to ``EXCERPT_CHARS``, else its first
        ``EXCERPT_CHARS`` characters followed by ``...``; ``raw_length`` is the full length."""
        raw = self.raw if isinstance(self.raw, str) else repr(self.raw)
        return {
            "error": "FormatParseError",
            "format": self.format_name,
            "reason": self.reason,
            "raw": raw if len(raw) <= EXCERPT_CHARS else raw[:EXCERPT_CHARS] + "...",
            "raw_length": len(raw),
        }


class UnknownFormatError(UserError, ValueError):
    """A format name that is not in the registry; the message lists the valid names."""

    def __init__(self, name: str, valid: tuple[str, ...], suggestion: str | None) -> None:
        hint = f" Did you mean {suggestion!r}?" if suggestion else ""
        super().__init__(f"unknown answer format {name!r}.{hint} Valid formats: {', '.join(valid)}")
        self.name = name
        self.valid = valid
        self.suggestion = suggestion

    def __reduce__(self):
        return (type(self), (self.name, self.valid, self.suggestion))

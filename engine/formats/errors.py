"""The errors of ``engine.formats``.

A malformed model answer is an expected outcome, not a crash: parse functions raise only
``FormatParseError``, which carries the format, a reason a person can act on and the raw text, and
turns into JSON for the pipeline's per-stage record and the CLI's stderr. ``AnswerRejected`` is the
reason-only form the helpers raise; the format object adds its name and the raw text.
"""

from __future__ import annotations

from typing import Any

from unilm_nav.errors import UserError

_PREVIEW_CHARS = 160


def _preview(raw: str) -> str:
    text = raw if len(raw) <= _PREVIEW_CHARS else raw[: _PREVIEW_CHARS - 3] + "..."
    return repr(text)


class AnswerRejected(UserError, ValueError):
    """Raised by helpers (conventions, extraction) with only a reason; formats wrap it."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason

    def __reduce__(self):  # keep picklable for worker processes
        return (type(self), (self.reason,))


class FormatParseError(UserError, ValueError):
    """A model answer that the named format could not read.

    ``format_name`` is the registry key (``qwen3-vl``, ``view-id``, ...), ``reason`` says what was
    wrong and, where it helps, what was expected; ``raw`` is the full model text.
    """

    def __init__(self, format_name: str, reason: str, raw: str) -> None:
        super().__init__(f"{format_name}: {reason} (answer: {_preview(raw)})")
        self.format_name = format_name
        self.reason = reason
        self.raw = raw

    def __reduce__(self):  # exceptions with custom __init__ do not pickle by default
        return (type(self), (self.format_name, self.reason, self.raw))

    def to_dict(self) -> dict[str, Any]:
        return {
            "error": "FormatParseError",
            "format": self.format_name,
            "reason": self.reason,
            "raw": self.raw,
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

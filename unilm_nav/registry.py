"""The one lookup of a name in a registry of plug-ins, with a "did you mean" error on a typo.

Every kind of plug-in (backends, pipeline and tuning presets, robots, scene families, baselines,
benchmark splits, stages, ...) is a ``Mapping`` from its name to the thing or to a lazy
``"module:Class"`` string, and is looked up with :func:`lookup`, so a typo reads the same
everywhere: ``unknown backend 'replai'; did you mean 'replay'? Valid names: openai, replay, ...``.

:class:`UnknownNameError` is a ``KeyError``, so a caller's ``except KeyError`` keeps working, and a
``UserError``, so the console script prints it as one line with exit status 2. A registry whose
callers catch ``ValueError`` derives its own error from it and ``ValueError`` (``UnknownRobotError``).
Standard library only: every layer may import this module.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

from unilm_nav.errors import UserError

V = TypeVar("V")

SUGGESTION_CUTOFF = 0.6  # difflib's default similarity ratio for a suggestion


class UnknownNameError(UserError, KeyError):
    """``name`` is not one of the ``kind`` registry's ``valid`` names; ``suggestion`` is the nearest one
    (``None`` when none is close). The message is ``args[0]``, as for any exception."""

    def __init__(self, name: Any, kind: str, valid: Iterable[str], suggestion: str | None = None) -> None:
        self.name, self.kind, self.valid, self.suggestion = name, kind, tuple(valid), suggestion
        super().__init__(self.describe())

    def describe(self) -> str:
        """The message; a subclass may keep an older wording that its callers match."""
        hint = f"; did you mean {self.suggestion!r}?" if self.suggestion else "."
        return f"unknown {self.kind} {self.name!r}{hint} Valid names: {', '.join(self.valid)}"

    def __str__(self) -> str:  # KeyError's own would print the message in quotes
        return str(self.args[0]) if self.args else ""

    def __reduce__(self):  # rebuilt from its fields in another process (multiprocessing workers)
        return (type(self), (self.name, self.kind, self.valid, self.suggestion))


def nearest(name: Any, names: Iterable[str], cutoff: float = SUGGESTION_CUTOFF) -> str | None:
    """The name of ``names`` most similar to ``name`` (difflib's ratio, at least ``cutoff``), or ``None``."""
    close = difflib.get_close_matches(str(name), list(names), n=1, cutoff=cutoff)
    return close[0] if close else None


def lookup(
    name: Any, registry: Mapping[str, V], kind: str, *, error: type[UnknownNameError] = UnknownNameError
) -> V:
    """``registry[name]``; an unknown (or unhashable) name raises ``error`` (an :class:`UnknownNameError`)
    naming ``kind``, the nearest registered name and all of them, sorted."""
    try:
        return registry[name]
    except (KeyError, TypeError):
        pass
    valid = sorted(registry)
    raise error(name, kind, valid, nearest(name, valid)) from None


__all__ = ["SUGGESTION_CUTOFF", "UnknownNameError", "lookup", "nearest"]

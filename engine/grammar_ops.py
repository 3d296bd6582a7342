"""One text form of every output constraint, and combining constraints.

``grammar_source`` is what both backends compile (``engine.constrained`` for transformers,
``backends.vllm_constraints`` for vLLM), so they constrain to the same strings. A JSON schema keeps
its properties in the order the format wrote them: xgrammar emits object keys in schema order, and
the formats list them in their native order (Qwen's ``{"point_2d": ..., "label": ...}``); sorting the
keys would force every answer off the order the models were trained on.

The merged view+affordance answer is the view-ID grammar, a newline, then the point grammar.
xgrammar concatenates the parsed grammars and prints the result as EBNF."""

from __future__ import annotations

import json
import re
from typing import Sequence

from unilm_nav.errors import UserError

from .types import Grammar

# xgrammar's C++ messages open with "[hh:mm:ss] /project/cpp/<file>.cc:<line>: "; the reason follows.
_XGRAMMAR_PREFIX = re.compile(r"^\[[\d:]+\]\s+\S+\.cc:\d+:\s*")


class GrammarError(UserError, ValueError):
    """A constraint (JSON schema, regex, EBNF) xgrammar cannot compile; a ValueError for older callers."""


def grammar_error_reason(error: BaseException) -> str:
    """xgrammar's reason for refusing a grammar, without its C++ source location, on one line."""
    text = " ".join(str(error).split())
    return _XGRAMMAR_PREFIX.sub("", text)[:400] or type(error).__name__


def check_grammar(grammar: Grammar) -> None:
    """Raise ``GrammarError`` (xgrammar's reason) unless ``grammar`` compiles: needs no tokenizer, so
    a bad ``--schema`` is refused before any model loads."""
    try:
        _to_xgrammar(grammar)
    except Exception as error:  # noqa: BLE001 - xgrammar raises RuntimeError and ValueError; name the reason
        raise GrammarError(
            f"{grammar.kind} constraint does not compile: {grammar_error_reason(error)}"
        ) from None


def grammar_source(grammar: Grammar) -> str:
    """The constraint as the text xgrammar compiles: a JSON schema in its own key order, else as given."""
    return json.dumps(grammar.value) if grammar.kind == "json_schema" else str(grammar.value)


def _to_xgrammar(grammar: Grammar):
    import xgrammar as xgr

    if grammar.kind == "json_schema":
        return xgr.Grammar.from_json_schema(grammar_source(grammar), any_whitespace=False, strict_mode=True)
    if grammar.kind == "regex":
        return xgr.Grammar.from_regex(grammar.value)
    return xgr.Grammar.from_ebnf(grammar.value)


def concat_grammars(grammars: Sequence[Grammar], separator: str = "\n") -> Grammar:
    """One EBNF grammar accepting each of ``grammars`` in turn, joined by ``separator``."""
    import re

    import xgrammar as xgr

    parts = []
    for index, grammar in enumerate(grammars):
        if index and separator:
            parts.append(xgr.Grammar.from_regex(re.escape(separator)))
        parts.append(_to_xgrammar(grammar))
    return Grammar(kind="ebnf", value=str(xgr.Grammar.concat(*parts)))

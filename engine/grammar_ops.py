"""Combining output constraints: the merged view+affordance answer is the view-ID grammar, a newline,
then the point grammar. xgrammar concatenates the parsed grammars and prints the result as EBNF."""

from __future__ import annotations

import json
from typing import Sequence

from .types import Grammar


def _to_xgrammar(grammar: Grammar):
    import xgrammar as xgr

    if grammar.kind == "json_schema":
        return xgr.Grammar.from_json_schema(json.dumps(grammar.value), any_whitespace=False, strict_mode=True)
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

"""JSON-schema / regex / EBNF constrained decoding for transformers generation, with xgrammar.

Why xgrammar: it is what vLLM's structured outputs use by default, so both backends constrain
with the same grammar engine; it compiles a grammar into token masks once per (tokenizer, grammar)
(``engine.grammar_cache``: once per process, and kept on disk) and fills a row's mask in well under
a millisecond per step. Its stock HF processor needs a grammar for every row; ours lets rows of a
batch go unconstrained (``None``) so mixed batches stay batched, fills the constrained rows' masks
in one call and masks the logits in place, so a 151k vocabulary is not copied per step.
"""

from __future__ import annotations

from typing import Sequence

import torch
from transformers import LogitsProcessor

from .grammar_cache import compiled_grammar, tokenizer_info
from .grammar_ops import GrammarError, grammar_error_reason, grammar_source
from .types import Grammar


class GrammarCompiler:
    """Compiles ``Grammar`` objects for one tokenizer (shared by every backend of the process)."""

    def __init__(self, tokenizer, vocab_size: int, stop_token_ids: Sequence[int]):
        self.vocab_size = vocab_size
        self._key, self._info = tokenizer_info(tokenizer, vocab_size, stop_token_ids)

    def compile(self, grammar: Grammar):
        value = grammar_source(grammar)
        try:
            return compiled_grammar(self._key, self._info, grammar.kind, value)
        except Exception as error:  # noqa: BLE001 - xgrammar raises several types; name the grammar
            raise GrammarError(
                f"cannot compile {grammar.kind} constraint {value[:200]!r}: {grammar_error_reason(error)}"
            ) from error


SPARSE_WORDS = 64
"""A row whose mask has at most this many nonzero 32-token words (at most 2,048 allowed tokens) is
masked by keeping its allowed logits and filling the rest, not by testing 151,936 bits."""


def apply_bitmask_cpu(
    scores: torch.Tensor, bitmask: torch.Tensor, rows: Sequence[int], vocab_size: int
) -> None:
    """``xgrammar.apply_token_bitmask_inplace`` on float32 CPU logits, for ``rows``; the same result.

    Why: xgrammar's CPU kernel tests every bit of a row, 151,936 of them at a real vocabulary, while a
    JSON or number grammar allows a handful of tokens at most steps (a digit, a key, a bracket). Such rows
    keep their few allowed logits and fill the rest with ``-inf``; rows
    that allow many tokens (inside a label string) go to xgrammar's kernel."""
    import numpy as np
    import xgrammar as xgr

    words = bitmask.numpy()
    dense, sparse, sparse_rows, sparse_ids = [], [], [], []
    for row in rows:
        nonzero = np.flatnonzero(words[row])
        if len(nonzero) > SPARSE_WORDS:
            dense.append(row)
            continue
        bits = np.unpackbits(
            words[row, nonzero].view(np.uint8).reshape(len(nonzero), 4), axis=1, bitorder="little"
        )
        allowed = (nonzero[:, None] * 32 + np.arange(32))[bits.astype(bool)]
        allowed = allowed[allowed < vocab_size]
        sparse.append(row)
        sparse_rows.append(np.full(len(allowed), row))
        sparse_ids.append(allowed)
    if sparse:  # one gather and one scatter for all sparse rows together
        at = (torch.from_numpy(np.concatenate(sparse_rows)), torch.from_numpy(np.concatenate(sparse_ids)))
        kept = scores[at]
        for row in sparse:
            scores[row, :vocab_size].fill_(float("-inf"))  # a view: a memset, no index tensors
        scores[at] = kept
    if dense:
        xgr.apply_token_bitmask_inplace(scores, bitmask, vocab_size=vocab_size, indices=dense)


class BatchGrammarLogitsProcessor(LogitsProcessor):
    """Masks logits so each constrained row follows its grammar; ``None`` rows are left free.

    One instance serves exactly one ``generate`` call (the matchers hold per-row state).
    """

    def __init__(self, compiled: Sequence[object | None], vocab_size: int):
        import xgrammar as xgr

        self._xgr = xgr
        self._rows = [i for i, c in enumerate(compiled) if c is not None]
        self._matchers = {i: xgr.GrammarMatcher(compiled[i]) for i in self._rows}
        self._bitmask = xgr.allocate_token_bitmask(len(compiled), vocab_size)
        # One thread: a row's mask is cheap to fill, so waking threads costs more than it saves
        # (docs/real_checkpoints.md, "Performance at the real vocabulary", "Where the time goes").
        self._batch = xgr.BatchGrammarMatcher(max_threads=1)
        self._vocab_size = vocab_size
        self._started = False

    def __call__(self, input_ids: torch.LongTensor, scores: torch.FloatTensor) -> torch.FloatTensor:
        if self._started:
            for i in self._rows:
                matcher = self._matchers[i]
                if not matcher.is_terminated():
                    matcher.accept_token(int(input_ids[i, -1]))
        self._started = True
        rows = [i for i in self._rows if not self._matchers[i].is_terminated()]
        if not rows:
            return scores
        self._batch.batch_fill_next_token_bitmask(
            [self._matchers[i] for i in rows], self._bitmask, indices=rows
        )
        if scores.dtype == torch.float32 and scores.device.type == "cpu":
            # generate's logits are a fresh float32 copy per step: mask them where they are
            apply_bitmask_cpu(scores, self._bitmask, rows, self._vocab_size)
            return scores
        index = torch.tensor(rows, dtype=torch.long, device=scores.device)
        masked = scores[index].to(torch.float32)
        self._xgr.apply_token_bitmask_inplace(
            masked, self._bitmask[index.cpu()].to(masked.device), vocab_size=self._vocab_size
        )
        scores = scores.clone()
        scores[index] = masked.to(scores.dtype)
        return scores

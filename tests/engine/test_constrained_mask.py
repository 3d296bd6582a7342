"""``engine.constrained.apply_bitmask_cpu`` gives exactly xgrammar's masked logits, for any mask."""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from unilm_nav.engine.constrained import SPARSE_WORDS, apply_bitmask_cpu


@settings(max_examples=60, deadline=None)
@given(
    # at least one whole 32-token word: below that xgrammar's own kernel masks allowed tokens of a row
    # whose only word is negative (vocab 1, word -1023868089: token 0 allowed, masked), an edge no
    # real vocabulary reaches
    vocab=st.integers(min_value=32, max_value=4000),
    padding=st.integers(min_value=0, max_value=70),
    rows=st.lists(
        st.tuples(st.sampled_from(["empty", "few", "many", "all"]), st.integers(0, 2**32 - 1)),
        min_size=1,
        max_size=5,
    ),
    skip=st.integers(min_value=-1, max_value=4),
)
def test_masked_logits_equal_xgrammars(vocab, padding, rows, skip):
    import xgrammar as xgr

    bitmask = xgr.allocate_token_bitmask(len(rows), vocab)
    for index, (kind, seed) in enumerate(rows):
        rng = np.random.default_rng(seed)
        words = bitmask.shape[1]
        if kind == "all":
            bitmask[index] = -1
        elif kind == "empty":
            bitmask[index] = 0
        else:
            bitmask[index] = 0
            count = rng.integers(1, 8) if kind == "few" else min(words, SPARSE_WORDS + 1 + rng.integers(0, 5))
            chosen = rng.choice(words, size=min(count, words), replace=False)
            bitmask[index, chosen] = torch.from_numpy(
                rng.integers(-(2**31), 2**31 - 1, len(chosen)).astype(np.int32)
            )
    scores = torch.randn(len(rows), vocab + padding, generator=torch.Generator().manual_seed(vocab))
    chosen_rows = [i for i in range(len(rows)) if i != skip]
    reference = scores.clone()
    xgr.apply_token_bitmask_inplace(reference, bitmask, vocab_size=vocab, indices=chosen_rows)
    ours = scores.clone()
    apply_bitmask_cpu(ours, bitmask, chosen_rows, vocab)
    # xgrammar also masks the rest of the last 32-token word past vocab_size (real vocabularies are
    # multiples of 32); ours leaves everything past vocab_size alone
    assert torch.equal(ours[:, :vocab], reference[:, :vocab])
    assert torch.equal(ours[:, vocab:], scores[:, vocab:])

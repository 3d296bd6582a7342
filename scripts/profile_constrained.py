"""Where constrained decoding's time goes at a checkpoint's vocabulary (docs/real_checkpoints.md).

    python scripts/profile_constrained.py runs/bench-real-vocab/Qwen3-VL-4B-Instruct   # after scripts/bench_real_vocab.sh

Prints, for the Qwen3-VL point grammar and the engine benchmark's 24 constrained requests: building
xgrammar's tokenizer table and compiling the grammar, then reading both back from the disk cache;
one row's mask fill at each step of the canonical answer; 24 rows' fill on one and two threads;
applying 24 rows' masks with xgrammar's CPU kernel and with ours; and the logits processor's share of
a constrained batch against free decoding of as many tokens.
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
import time


def _ms(function, repeats: int = 20) -> float:
    start = time.perf_counter()
    for _ in range(repeats):
        function()
    return (time.perf_counter() - start) / repeats * 1000


def main(model: str) -> None:
    import os

    os.environ["UNILM_NAV_CACHE_DIR"] = tempfile.mkdtemp(prefix="profile-cache-")
    import torch
    import xgrammar as xgr
    from unilm_nav.engine import constrained, grammar_cache
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.engine.bench import EngineBenchConfig, workload
    from unilm_nav.engine.formats import get_format
    from unilm_nav.engine.grammar_ops import grammar_source

    backend = create_backend("transformers", BackendConfig(model=model, max_batch_size=32, device="cpu"))
    vocab = int(backend.model.get_output_embeddings().weight.shape[0])
    stops, tokenizer = backend.stop_token_ids, backend.tokenizer
    source = grammar_source(get_format("qwen3-vl").grammar())
    for label in ("build", "read back from disk"):
        for memo in (grammar_cache._INFOS, grammar_cache._COMPILERS, grammar_cache._GRAMMARS):
            memo.clear()
        start = time.perf_counter()
        key, info = grammar_cache.tokenizer_info(tokenizer, vocab, stops)
        table = time.perf_counter() - start
        start = time.perf_counter()
        grammar = grammar_cache.compiled_grammar(key, info, "json_schema", source)
        print(
            f"{label}: tokenizer table {table:.2f} s, Qwen3-VL point grammar {time.perf_counter() - start:.3f} s"
        )

    matcher, bitmask = xgr.GrammarMatcher(grammar), xgr.allocate_token_bitmask(1, vocab)
    worst = 0.0
    for token in tokenizer.encode('[{"point_2d": [500, 500], "label": "red cup"}]', add_special_tokens=False):
        worst = max(worst, _ms(lambda: matcher.fill_next_token_bitmask(bitmask, 0), 5))
        matcher.accept_token(token)
    print(f"one row's mask fill, slowest step of the canonical answer: {worst:.3f} ms")

    matchers, rows = [xgr.GrammarMatcher(grammar) for _ in range(24)], list(range(24))
    bitmask = xgr.allocate_token_bitmask(24, vocab)
    for threads in (1, 2):
        batch = xgr.BatchGrammarMatcher(max_threads=threads)
        print(
            f"24 rows' mask fill on {threads} thread(s): "
            f"{_ms(lambda: batch.batch_fill_next_token_bitmask(matchers, bitmask, indices=rows)):.3f} ms"
        )
    scores = torch.randn(24, vocab)
    kernel = _ms(
        lambda: xgr.apply_token_bitmask_inplace(scores.clone(), bitmask, vocab_size=vocab, indices=rows)
    )
    ours = _ms(lambda: constrained.apply_bitmask_cpu(scores.clone(), bitmask, rows, vocab))
    copy = _ms(lambda: scores.clone())
    print(
        f"applying 24 rows' masks (first step): xgrammar's kernel {kernel - copy:.1f} ms, ours {ours - copy:.1f} ms"
    )

    requests, constrained_requests = workload(EngineBenchConfig(requests=24))
    backend.generate(constrained_requests[:3])
    backend.generate(requests[:3])
    steps = max(g.completion_tokens for g in backend.generate(constrained_requests))
    matched = [
        dataclasses.replace(r, sampling=dataclasses.replace(r.sampling, max_new_tokens=steps))
        for r in requests
    ]
    spent = [0.0]
    call = constrained.BatchGrammarLogitsProcessor.__call__

    def timed(self, input_ids, logits):
        start = time.perf_counter()
        out = call(self, input_ids, logits)
        spent[0] += time.perf_counter() - start
        return out

    constrained.BatchGrammarLogitsProcessor.__call__ = timed
    start = time.perf_counter()
    backend.generate(matched)
    free = time.perf_counter() - start
    start = time.perf_counter()
    backend.generate(constrained_requests)
    print(
        f"24 requests, {steps} steps: free {free:.2f} s, constrained {time.perf_counter() - start:.2f} s, "
        f"of which the logits processor {spent[0]:.2f} s"
    )


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python scripts/profile_constrained.py CHECKPOINT_DIR")
    main(sys.argv[1])

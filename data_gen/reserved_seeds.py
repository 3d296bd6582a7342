"""The scene base seeds the benchmark's splits own; training data must come from other scenes.

Why in data_gen: ``unilm-nav gen`` refuses these seeds (``data_gen.config``) and the benchmark
builds its splits from them (``eval.splits``); the lower layer holds the table both read.
"""

from __future__ import annotations

RESERVED_BASE_SEEDS = {"smoke": 900_001, "val": 900_002, "test": 900_003}

__all__ = ["RESERVED_BASE_SEEDS"]

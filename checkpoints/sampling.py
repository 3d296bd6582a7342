"""Decoding settings: what a backend is told to apply, and what the registry records as a model's
reference settings.

Why here, below the engine: the registry (``checkpoints.registry``) names each model's reference
sampling, and the engine's requests carry the settings to apply; both use this one type, and the
checkpoints layer imports nothing from the engine. ``unilm_nav.engine.types`` re-exports it.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SamplingParams:
    """Decoding settings. ``temperature == 0`` means greedy decoding.

    ``max_new_tokens`` is a hard cap on the answer; ``thinking_budget`` caps the free reasoning phase
    of Thinking models (tokens before ``</think>``) when a constrained answer follows. These are all
    the settings a backend applies: a checkpoint's ``generation_config.json`` adds nothing to them
    (``backends.prompting.effective_sampling``).
    """

    temperature: float = 0.0
    top_p: float = 1.0
    top_k: int = 0
    repetition_penalty: float = 1.0
    max_new_tokens: int = 128
    thinking_budget: int = 512
    seed: int = 0

    @property
    def greedy(self) -> bool:
        return self.temperature <= 0.0


__all__ = ["SamplingParams"]

"""The settings a checkpoint recommends for ``unilm-nav demo``: ``unilm_nav.json``'s ``recommended``.

Why: the embedded model does best with a pipeline preset and backend that a real checkpoint does
not want; a demo flag per finding would make every user type them, and a demo default for all
checkpoints would change what a real checkpoint runs. So the checkpoint's own best choice (its
figures: docs/results.md, section "The benchmark table") travels with it, as its pointer head
does, and only the demo reads it; the benchmark's command lines stay explicit. The shipped
checkpoint's block (``why`` is free text for the reader)::

    "recommended": {"preset": "zoom_snap_repair", "backend": "transformers-pointer",
                    "why": "its best measured preset on the benchmark's test split, ..."}

``preset``, ``backend`` and ``stage_models`` (``{"stage": "model name or folder"}``, e.g. a grounding
model for ``"affordance"``) are optional; a checkpoint without the block recommends nothing.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from unilm_nav.checkpoints.resolve import CheckpointError

METADATA_FILE = "unilm_nav.json"


@dataclass(frozen=True)
class RecommendedSettings:
    """``preset`` and ``backend`` (``None``: none recommended), ``stage_models`` as ``(stage, model)`` pairs, and
    ``source``, the file they came from (empty when there was none)."""

    preset: str | None = None
    backend: str | None = None
    stage_models: tuple[tuple[str, str], ...] = ()
    source: str = ""


def recommended_settings(checkpoint_dir) -> RecommendedSettings:
    """The ``recommended`` block of ``checkpoint_dir/unilm_nav.json``, checked: an unknown preset or
    stage, or a value of the wrong type, raises ``CheckpointError`` naming the file and the field."""
    file = Path(checkpoint_dir) / METADATA_FILE
    if not file.is_file():
        return RecommendedSettings()
    try:
        metadata = json.loads(file.read_text())
    except json.JSONDecodeError as error:
        raise CheckpointError(f"{file} is not valid JSON: {error}") from None
    block = metadata.get("recommended") if isinstance(metadata, dict) else None
    if block is None:
        return RecommendedSettings()
    if not isinstance(block, dict):
        raise CheckpointError(f"{file}: 'recommended' must be an object, got {type(block).__name__}")
    preset = block.get("preset")
    if preset is not None:
        from .pipeline_config import PRESETS

        if not isinstance(preset, str) or preset not in PRESETS:
            raise CheckpointError(
                f"{file}: recommended.preset {preset!r} is not a preset; presets: {', '.join(PRESETS)}"
            )
    backend = block.get("backend")
    if backend is not None:
        from .backends.base import BACKENDS

        if not isinstance(backend, str) or backend not in BACKENDS:
            raise CheckpointError(
                f"{file}: recommended.backend {backend!r} is not a backend; "
                f"backends: {', '.join(sorted(BACKENDS))}"
            )
    stages = block.get("stage_models") or {}
    if not isinstance(stages, dict) or not all(isinstance(m, str) and m for m in stages.values()):
        raise CheckpointError(
            f"{file}: recommended.stage_models must map stage names to model names, got {stages!r}"
        )
    from .stage_models import StageModelError, expand_stage_models

    pairs = tuple((str(stage), model) for stage, model in stages.items())
    try:
        expand_stage_models(pairs)
    except StageModelError as error:
        raise CheckpointError(f"{file}: recommended.stage_models: {error}") from None
    return RecommendedSettings(preset=preset, backend=backend, stage_models=pairs, source=str(file))


__all__ = ["METADATA_FILE", "RecommendedSettings", "recommended_settings"]

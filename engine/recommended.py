"""The settings a checkpoint recommends: ``unilm_nav.json``'s ``recommended``, and the one rule by which
``unilm-nav demo``, ``run`` and ``eval`` take it (``resolve_method_settings``).

Why: the embedded model does best with a pipeline preset and backend that a real checkpoint does
not want; a flag per finding would make every user type them, and one default for all checkpoints
would change what a real checkpoint runs. So the checkpoint's own best choice (its figures:
docs/results.md, section "The benchmark table") travels with it, as its pointer head does.

The rule: an option the user gives wins; an option left out takes the checkpoint's recommendation,
unless ``use_recommended`` is off (``--no-recommended``), and otherwise ``default`` / ``transformers``
/ no stage models. Only a checkpoint that runs in this process recommends: a baseline, ``--backend
replay`` (the answers come from a file) and ``--backend openai`` (the server holds the model) take
nothing. The shipped checkpoint's block (``why`` is free text for the reader)::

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

from .backend_flags import OPENAI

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


PLAIN_PRESET, PLAIN_BACKEND = "default", "transformers"  # what an option left out is without a recommendation
NOT_RECOMMENDING_BACKENDS = ("replay", OPENAI)  # no checkpoint runs here, so none recommends


@dataclass(frozen=True)
class MethodSettings:
    """The preset, backend and stage models a command runs, and which of them (``taken``, names among
    ``preset``, ``backend``, ``stage_models``) came from the recommendation in ``source`` (the
    ``unilm_nav.json``; empty when nothing was taken)."""

    preset: str
    backend: str
    stage_models: tuple[tuple[str, str], ...]
    source: str = ""
    taken: tuple[str, ...] = ()

    def record(self) -> dict:
        """``{"recommended_by": file or None, "recommended_fields": [...]}``, as every run folder saves it."""
        return {"recommended_by": self.source or None, "recommended_fields": list(self.taken)}


def resolve_method_settings(
    model: str,
    preset: str | None = None,
    backend: str | None = None,
    stage_models: tuple[tuple[str, str], ...] | None = None,
    use_recommended: bool = True,
) -> MethodSettings:
    """The one rule (module docstring) for ``model`` and the options the user gave (``None``: left
    out; ``stage_models=()`` is given: none). ``model`` is located (``checkpoints.resolve.locate``)
    only to read its recommendation: a name that is no checkpoint raises ``CheckpointError`` here,
    before anything loads; a bad ``recommended`` block raises it naming the file and the field."""
    recommended = RecommendedSettings()
    if use_recommended and model and backend not in NOT_RECOMMENDING_BACKENDS:
        from unilm_nav.checkpoints.resolve import locate

        path, _entry = locate(model)
        if path.is_dir():
            recommended = recommended_settings(path)
    taken = []
    if preset is None and recommended.preset is not None:
        preset = recommended.preset
        taken.append("preset")
    if backend is None and recommended.backend is not None:
        backend = recommended.backend
        taken.append("backend")
    if stage_models is None and recommended.stage_models:
        stage_models = recommended.stage_models
        taken.append("stage_models")
    return MethodSettings(
        preset=preset or PLAIN_PRESET,
        backend=backend or PLAIN_BACKEND,
        stage_models=tuple(stage_models or ()),
        source=recommended.source if taken else "",
        taken=tuple(taken),
    )


def check_checkpoints(
    backend: str,
    model: str,
    stage_models: tuple[tuple[str, str], ...] = (),
    thinking_model: str | None = None,
    adapter: str | None = None,
) -> None:
    """Read every checkpoint a method on ``backend`` will load (``checkpoints.resolve.resolve_checkpoint``:
    found, its config.json, weights and tokenizer there) and its ``adapter`` (``adapters.validate_adapter``),
    so a wrong name or an incomplete folder raises ``CheckpointError`` / ``AdapterError`` before the
    model loads and before a run folder is written. No checkpoint loads here for ``replay`` and
    ``openai``: nothing to check."""
    if backend in NOT_RECOMMENDING_BACKENDS:
        return
    from unilm_nav.checkpoints.resolve import resolve_checkpoint

    from .stage_models import expand_stage_models, stage_model_names

    names = [model] if model else []
    names += stage_model_names(expand_stage_models(stage_models))
    names += [thinking_model] if thinking_model else []
    for name in dict.fromkeys(names):
        resolve_checkpoint(name)
    if adapter:
        from .adapters import validate_adapter

        validate_adapter(adapter)


__all__ = [
    "METADATA_FILE",
    "MethodSettings",
    "check_checkpoints",
    "RecommendedSettings",
    "recommended_settings",
    "resolve_method_settings",
]

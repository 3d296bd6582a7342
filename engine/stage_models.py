"""Per-stage checkpoints: ``--stage-model STAGE=MODEL`` runs one pipeline stage on another model.

Why: the paper's per-stage ablation (a Thinking model for the base pose) generalised. A grounding
model (RoboBrain, or our tiny model before its pose drill, whose pointer head finds the target more
often) can answer the affordance stage while another model selects the view and reasons the pose.

Each distinct model becomes one backend, keyed ``model:<MODEL>``; its stages are added to the
preset's ``stage_backends`` (a stage named here replaces the preset's assignment of it). Naming
``affordance`` also assigns the stages that ground the same target again (``affordance_zoom``, the
second look on a crop, and ``refinement``, the look after reaching the pose) unless those are named
themselves: a user who swaps the grounding model expects every grounding call to use it.
"""

from __future__ import annotations

import dataclasses

from unilm_nav.errors import UserError

from .pipeline_config import STAGES, PipelineConfig, check_stage

# stages that ground the target again and follow the model given for ``affordance``
GROUNDING_FOLLOWERS = {"affordance": ("affordance_zoom", "refinement")}


class StageModelError(UserError, ValueError):
    """A ``STAGE=MODEL`` pair that names no stage, no model, or a stage twice."""


def backend_key(model: str) -> str:
    """The backend key of a per-stage model in ``PipelineConfig.stage_backends``."""
    return f"model:{model}"


def parse_stage_model(text: str) -> tuple[str, str]:
    """``"affordance=runs/x/model"`` -> ``("affordance", "runs/x/model")``; a bad pair raises
    ``StageModelError`` naming the text and the valid stages."""
    stage, sep, model = text.partition("=")
    stage, model = stage.strip(), model.strip()
    if not sep or not model:
        raise StageModelError(
            f"--stage-model {text!r}: expected STAGE=MODEL, e.g. affordance=runs/grounder/model"
        )
    try:
        check_stage(stage)
    except KeyError as error:
        raise StageModelError(f"--stage-model {text!r}: {error}") from None
    return stage, model


def stage_model_argument(text: str) -> tuple[str, str]:
    """``parse_stage_model`` as an argparse ``type``: a bad pair is a usage error, not a traceback."""
    import argparse

    try:
        return parse_stage_model(text)
    except StageModelError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


STAGE_MODEL_HELP = (
    "STAGE=MODEL: run that pipeline stage on another checkpoint (repeatable; stages: "
    f"{', '.join(STAGES)}; affordance also covers its zoom and refinement calls)"
)


def expand_stage_models(pairs) -> tuple[tuple[str, str], ...]:
    """The ``(stage, model)`` pairs with the grounding followers filled in, in a stable order; a stage
    named twice raises ``StageModelError``."""
    named: dict[str, str] = {}
    for stage, model in pairs:
        try:
            check_stage(stage)
        except KeyError as error:
            raise StageModelError(f"stage model for {error}") from None
        if stage in named:
            raise StageModelError(f"stage {stage!r} is given two models: {named[stage]!r} and {model!r}")
        named[stage] = model
    expanded = dict(named)
    for stage, followers in GROUNDING_FOLLOWERS.items():
        for follower in followers:
            if stage in named and follower not in named:
                expanded[follower] = named[stage]
    return tuple((stage, expanded[stage]) for stage in STAGES if stage in expanded)


def with_stage_models(preset: PipelineConfig, pairs) -> PipelineConfig:
    """``preset`` with each stage of ``pairs`` (expanded) assigned to its model's backend key."""
    expanded = expand_stage_models(pairs)
    if not expanded:
        return preset
    assigned = {stage for stage, _ in expanded}
    kept = tuple((stage, key) for stage, key in preset.stage_backends if stage not in assigned)
    return dataclasses.replace(preset, stage_backends=kept + tuple((s, backend_key(m)) for s, m in expanded))


def stage_model_names(pairs) -> tuple[str, ...]:
    """The distinct models of ``pairs``, in first-named order (one backend each)."""
    return tuple(dict.fromkeys(model for _, model in pairs))


def create_stage_backends(kind: str, main_config, pairs) -> dict:
    """One backend per distinct model of ``pairs`` (expanded), keyed by ``backend_key``: backend
    ``kind`` and ``main_config``'s options (device, readout; for ``openai`` the server's URL, token and
    limits: the stage model is another model the same server serves) with that model and no adapter.
    The replay backend answers every stage from its file, so it is refused."""
    import dataclasses

    from .backends import create_backend

    names = stage_model_names(expand_stage_models(pairs))
    if names and kind == "replay":
        raise StageModelError(
            "stage models need --backend transformers, vllm or openai: replay answers every stage "
            "from its file"
        )
    return {
        backend_key(model): create_backend(
            kind, dataclasses.replace(main_config, model=model, adapter=None, answers=None)
        )
        for model in names
    }


__all__ = [
    "GROUNDING_FOLLOWERS",
    "STAGE_MODEL_HELP",
    "StageModelError",
    "stage_model_argument",
    "backend_key",
    "create_stage_backends",
    "expand_stage_models",
    "parse_stage_model",
    "stage_model_names",
    "with_stage_models",
]

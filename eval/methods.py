"""Which method a benchmark run evaluates: a baseline by name, or the pipeline (any preset) on any
backend, model and adapter. ``create_method`` builds it inside the process that runs it (each worker
has its own backend), so a ``MethodConfig`` is all that crosses process boundaries.

The pipeline gets a whole batch of legs in one ``Pipeline.run_batch`` call, so each stage is one
batched backend request across episodes. ``affordance_refinement`` re-observes from the simulator:
the robot's camera rendered at the goal pose in the leg's scene (``observe``).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from unilm_nav.engine.backend_flags import OPENAI, ClientSettings

from unilm_nav.errors import UserError

from .baselines import BASELINES, Method, get_baseline
from .goal import Goal, goal_from_pipeline

# Backends whose answers differ from the model's text get a tag in the run's name, so two runs of one
# model read differently never share a row name (the names earlier runs were written under).
BACKEND_TAGS = {"transformers-pointer": "+pointer", "transformers-pointer-views": "+pointer+views"}


class MethodConfigError(UserError, ValueError):
    """The method flags of ``unilm-nav eval`` do not make one method (a ValueError for older callers)."""


@dataclass(frozen=True)
class MethodConfig:
    """``baseline`` (oracle | heuristic | no_last_mile | random) or a pipeline run: ``model`` on
    ``backend`` (transformers | vllm | replay with ``answers``), optional LoRA ``adapter``, the
    pipeline ``preset`` (an ablation), for ``thinking_base_pose`` a ``thinking_model``, and
    ``stage_models``: ``(stage, model)`` pairs that run those stages on other checkpoints
    (``engine.stage_models``; the same backend kind and readout options as ``model``).

    ``client``: how ``backend="openai"`` reaches its server (``engine.backend_flags``); ``model`` is
    then the served model's name (empty: the server's first). It is connection detail, not part of
    what decides an outcome: ``resolved`` leaves it out, so a resume or a shard merge accepts another
    server URL."""

    baseline: str | None = None
    model: str = ""
    backend: str = "transformers"
    adapter: str | None = None
    answers: str | None = None
    preset: str = "default"
    thinking_model: str | None = None
    device: str = "auto"
    dtype: str = "auto"
    max_batch_size: int = 8
    stage_models: tuple[tuple[str, str], ...] = ()
    client: ClientSettings = field(default_factory=ClientSettings)

    def __post_init__(self) -> None:
        if self.baseline is not None:
            get_baseline(self.baseline)  # raises with the valid names
            if self.stage_models:
                raise MethodConfigError(
                    f"--stage-model: baseline {self.baseline!r} runs no model, so no stage models"
                )
            if self.client.given():
                from unilm_nav.engine.backend_flags import FLAGS, BackendFlagError

                shown = ", ".join(FLAGS[k] for k in self.client.given())
                raise BackendFlagError(f"--baseline {self.baseline} runs no model: drop {shown}")
        elif not (self.model or self.answers or self.backend == OPENAI):
            raise MethodConfigError("give --baseline NAME, --model M, or (--backend replay) --answers FILE")
        else:
            from unilm_nav.engine.pipeline_config import get_preset
            from unilm_nav.engine.stage_models import expand_stage_models

            get_preset(self.preset)
            self.client.check(self.backend)
            expand_stage_models(self.stage_models)  # unknown stage, a stage twice: StageModelError
            if self.stage_models and self.backend == "replay":
                raise MethodConfigError(
                    "--stage-model: the replay backend answers every stage from its --answers file; "
                    "stage models need --backend transformers, vllm or openai"
                )

    @property
    def name(self) -> str:
        """The row name in reports: the baseline, or ``preset/model[+adapter]`` (``model``: the backend's
        name when none is given, e.g. ``default/openai`` for a server's first model)."""
        if self.baseline is not None:
            return self.baseline
        model = Path(self.model.rstrip("/")).name if self.model else self.backend
        adapter = f"+{Path(self.adapter.rstrip('/')).name}" if self.adapter else ""
        readout = BACKEND_TAGS.get(self.backend, "")
        stages = "".join(f"+{stage}={Path(name.rstrip('/')).name}" for stage, name in self.stage_models)
        return f"{self.preset}/{model}{adapter}{readout}{stages}"

    def resolved(self) -> dict:
        """The fields that decide outcomes, as JSON (``client`` left out: see the class docstring)."""
        fields = dataclasses.asdict(self)
        fields.pop("client")
        return fields

    def pipeline_config(self) -> dict | None:
        """The whole ``PipelineConfig`` the preset (and stage models) resolve to, snap and repair
        settings included, as JSON; ``None`` for a baseline. Saved beside the resolved config so a
        run says every setting it ran with, while resuming still compares only ``resolved``."""
        if self.baseline is not None:
            return None
        from unilm_nav.engine.pipeline_config import get_preset
        from unilm_nav.engine.stage_models import with_stage_models

        return json.loads(json.dumps(with_stage_models(get_preset(self.preset), self.stage_models).to_dict()))


def observe(leg, pose_world, settings):
    """The robot camera's ``Observation`` at world ``pose_world`` in the leg's scene (a new view)."""
    from unilm_nav.data_gen.episodes import ROBOT_VIEW_GROUPS, make_renderer
    from unilm_nav.engine.episode import Observation
    from unilm_nav.engine.geometry import base_pose_to_matrix

    robot = leg.episode.robot_config
    intrinsics = leg.episode.observations[0].intrinsics
    T_world_cam = base_pose_to_matrix(*pose_world) @ robot.T_base_cam()
    renderer = make_renderer(leg.scene.model, intrinsics, settings.render_config())
    try:
        view = renderer.render(leg.scene.data, T_world_cam, intrinsics, geom_groups=ROBOT_VIEW_GROUPS)
    finally:
        renderer.close()
    return Observation(view.rgb, view.depth, intrinsics, T_world_cam, tuple(float(v) for v in pose_world))


class PipelineMethod(Method):
    # called with each stage's name as the stage starts (``unilm-nav demo``'s progress lines); None: quiet
    stage_progress: Callable[[str], None] | None = None

    def __init__(self, cfg: MethodConfig, settings):
        from unilm_nav.engine.backends import BackendConfig, create_backend
        from unilm_nav.engine.pipeline import Pipeline
        from unilm_nav.engine.pipeline_config import get_preset
        from unilm_nav.engine.stage_models import create_stage_backends, with_stage_models

        self.name, self.settings = cfg.name, settings
        preset = with_stage_models(get_preset(cfg.preset), cfg.stage_models)
        backend_cfg = cfg.client.apply(
            BackendConfig(
                model=cfg.model,
                adapter=cfg.adapter,
                answers=cfg.answers,
                device=cfg.device,
                dtype=cfg.dtype,
                max_batch_size=cfg.max_batch_size,
            )
        )
        self.backends = {"default": create_backend(cfg.backend, backend_cfg)}
        self.backends.update(create_stage_backends(cfg.backend, backend_cfg, cfg.stage_models))
        if any(key == "thinking" for _, key in preset.stage_backends):
            thinking = (
                OPENAI if cfg.backend == OPENAI else "transformers"
            )  # a served Thinking model: the same server
            self.backends["thinking"] = (
                create_backend(
                    thinking, cfg.client.apply(BackendConfig(model=cfg.thinking_model, device=cfg.device))
                )
                if cfg.thinking_model
                else self.backends["default"]
            )
        self.pipeline = Pipeline(self.backends, preset)

    def goals(self, legs) -> list[Goal]:
        by_id = {leg.leg_id: leg for leg in legs}

        def reobserve(episode, pose_world):
            return observe(by_id[episode.episode_id], pose_world, self.settings)

        results = self.pipeline.run_batch(
            [leg.episode for leg in legs], reobserve=reobserve, progress=self.stage_progress
        )
        return [goal_from_pipeline(r) for r in results]

    def close(self) -> None:
        for backend in {id(b): b for b in self.backends.values()}.values():
            backend.close()


def create_method(cfg: MethodConfig, settings) -> Method:
    """The method ``cfg`` names, built in this process."""
    if cfg.baseline is not None:
        return get_baseline(cfg.baseline)
    return PipelineMethod(cfg, settings)


__all__ = ["BASELINES", "MethodConfig", "MethodConfigError", "PipelineMethod", "create_method", "observe"]

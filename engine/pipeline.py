"""The UniLM-Nav pipeline: view selection → affordance grounding → lifting → base pose → world goal.

With the chain of steps it runs (``engine.pipeline_steps``; ``steps_for`` composes the chain a config
asks for), the only code that knows every part (backends, formats, prompts, geometry, robots). It
runs a list of episodes step by step, so each model stage is one batched backend call for all
episodes; every stage is timed and recorded, and a stage that cannot produce a usable answer after
its retries ends that episode with a typed failure in its result, never an exception.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable, Mapping, Sequence

from . import prompts
from .backends.base import Backend
from .episode import Episode
from .pipeline_config import PipelineConfig
from .pipeline_result import PipelineResult
from .pipeline_steps import AskConfig, EpisodeState, Reobserve, Step, StepContext, steps_for
from .pipeline_steps.answers import _read_point  # noqa: F401 - its home before the steps (tests read it)
from .pose_check import OccupancyGrid

__all__ = ["Pipeline", "Reobserve"]


class Pipeline:
    """Runs episodes through the configured chain of steps with one backend per stage.

    ``steps``: the chain to run instead of the one ``config`` composes (``steps_for(config)``), e.g.
    that chain with a step left out or one of the caller's own ``Step`` objects put in."""

    def __init__(
        self,
        backends: Backend | Mapping[str, Backend],
        config: PipelineConfig = PipelineConfig(),
        steps: Sequence[Step] | None = None,
    ):
        self.backends = {"default": backends} if isinstance(backends, Backend) else dict(backends)
        self.config = config
        if "default" not in self.backends:
            raise KeyError(f"Pipeline needs a 'default' backend; got {sorted(self.backends)}")
        for stage, key in config.stage_backends:
            if key not in self.backends:
                raise KeyError(
                    f"stage {stage!r} is assigned backend {key!r}, but only {sorted(self.backends)} were given"
                )
        self.steps: tuple[Step, ...] = tuple(steps_for(config) if steps is None else steps)
        self.context = StepContext(self.backends, AskConfig.of(config))

    def backend(self, stage: str) -> Backend:
        return self.context.backend(stage)

    def point_format(self, stage: str):
        return self.context.point_format(stage)

    def run(self, episode: Episode, **kwargs) -> PipelineResult:
        return self.run_batch([episode], **kwargs)[0]

    def run_batch(
        self,
        episodes: Sequence[Episode],
        reobserve: Reobserve | None = None,
        occupancy: Sequence[OccupancyGrid | None] | None = None,
        progress: Callable[[str], None] | None = None,
    ) -> list[PipelineResult]:
        """Run every episode; ``occupancy`` (per episode) replaces the depth-built map for verify_pose.
        ``progress`` is called with each stage's name as the stage starts (the commands' feedback)."""
        start = time.perf_counter()
        states = [EpisodeState(e, self._new_result(e)) for e in episodes]
        for state, grid in zip(states, occupancy if occupancy is not None else ()):
            state.give_grid(grid)
        context = dataclasses.replace(self.context, reobserve=reobserve)
        for step in self.steps:
            announced = step.announces()
            if announced is not None and progress is not None:
                progress(announced)
            step.run([s for s in states if s.alive], context)
        elapsed = time.perf_counter() - start
        for s in states:
            r = s.result
            r.selected_view = s.view
            r.affordance_pixel = s.pixel
            if s.target_base is not None:
                r.target_base = tuple(float(v) for v in s.target_base)
                if r.target_world is None:
                    r.target_world = tuple(float(v) for v in s.target_world)
            r.total_latency_s = elapsed
        return [s.result for s in states]

    def _new_result(self, episode: Episode) -> PipelineResult:
        return PipelineResult(
            episode_id=episode.episode_id,
            preset=self.config.name,
            robot=episode.robot,
            task=dict(vars(episode.task)),
            prompt_version=prompts.PROMPT_VERSION,
            pipeline_config=self.config.to_dict(),
        )

"""``lifting``: the affordance pixel and its depth to a 3-D target in the selected view's base frame
and the world (m). No model call; a pixel without usable depth fails the episode here, its record
saying why (``DepthUnavailableError.to_dict``)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

from ..geometry import DepthUnavailableError, lift_pixel_to_base_frame_with_depth, transform_point
from ..pipeline_config import PipelineConfig
from ..pipeline_result import StageRecord
from .context import StepContext
from .state import EpisodeState, Step


@dataclass(frozen=True)
class LiftConfig:
    """``depth_window``: the side (px) of the depth window read around a pixel (``PipelineConfig.depth_window``)."""

    depth_window: int

    @classmethod
    def of(cls, config: PipelineConfig) -> LiftConfig:
        return cls(config.depth_window)


@dataclass(frozen=True)
class Lifting(Step):
    config: LiftConfig
    name: ClassVar[str] = "lifting"

    def announces(self) -> str | None:
        return None  # geometry only: the commands' progress lines name the model stages

    def run(self, states: list[EpisodeState], context: StepContext) -> None:
        for s in states:
            obs = s.selected
            tic = time.perf_counter()
            try:
                lifted = lift_pixel_to_base_frame_with_depth(
                    *s.pixel, obs.depth, obs.intrinsics, obs.T_base_cam, window=self.config.depth_window
                )
            except (DepthUnavailableError, ValueError) as error:
                why = error.to_dict() if isinstance(error, DepthUnavailableError) else None
                s.result.stages.append(
                    StageRecord(
                        self.name,
                        status="failed",
                        parsed=why,
                        error=str(error),
                        latency_s=time.perf_counter() - tic,
                    )
                )
                s.fail(self.name, str(error))
                continue
            s.target_base = lifted.point
            s.target_world = transform_point(obs.T_world_base, s.target_base)
            # How far the depth window widened (and over how many valid pixels) goes in the record:
            # a target filled in from around a depth hole is visible in result.json.
            depth = lifted.depth.to_dict() if lifted.depth is not None else {}
            s.result.stages.append(
                StageRecord(
                    self.name,
                    parsed={"target_base": [float(v) for v in s.target_base], **depth},
                    latency_s=time.perf_counter() - tic,
                )
            )

"""``affordance_snap``: move each point onto the object or free surface the depth view shows.

No model call: ``geometry.point_snap`` with the step's ``SnapConfig`` (``PipelineConfig.snap``). The
stage record keeps the point before and after, and why it moved or did not.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

from ..geometry.point_snap import SnapConfig, snap_point
from ..pipeline_result import StageRecord
from .context import StepContext
from .state import EpisodeState, Step


@dataclass(frozen=True)
class AffordanceSnap(Step):
    config: SnapConfig = SnapConfig()
    name: ClassVar[str] = "affordance_snap"

    def run(self, states: list[EpisodeState], context: StepContext) -> None:
        for s in states:
            tic = time.perf_counter()
            view = s.selected
            try:
                snap = snap_point(
                    s.episode.task.kind, *s.pixel, view.depth, view.intrinsics, view.T_world_cam, self.config
                )
            except ValueError as error:  # a point outside the view: lifting reports it
                s.result.stages.append(
                    StageRecord(
                        self.name, status="skipped", error=str(error), latency_s=time.perf_counter() - tic
                    )
                )
                continue
            s.result.stages.append(
                StageRecord(
                    self.name,
                    parsed={"from": list(s.pixel), **snap.to_dict()},
                    latency_s=time.perf_counter() - tic,
                )
            )
            s.pixel = snap.pixel

"""What every step shares: one episode in flight (``EpisodeState``) and the step interface (``Step``).

A step reads and writes the states of the episodes still alive; ``EpisodeState.fail`` ends an
episode with a typed failure (the stage and why), so no step raises for a bad answer or a bad view.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, ClassVar

import numpy as np

from ..episode import Episode, Observation
from ..pipeline_result import PipelineResult
from ..pose_check import OccupancyGrid, grid_from_depth
from ..robots import RobotConfig

if TYPE_CHECKING:
    from .context import StepContext

# (episode, world pose (x, y, theta)) -> the view from there: how refinement looks again
Reobserve = Callable[[Episode, tuple[float, float, float]], Observation]


@dataclass
class EpisodeState:
    """One episode in flight: what the steps so far decided, and its result being written.

    ``view``/``pixel``: the selected view and the affordance pixel in it; ``target_base`` (the view's
    base frame) and ``target_world`` (m); ``stand_xy``: where to stand in that base frame (m), chosen
    by ``stand_stage`` (``base_pose`` or ``floor_point``: a heading that cannot be had fails that
    stage); ``pose_answer``: the model's base-pose answer, if it gave one; ``feedback``: what the
    next base-pose question says about the previous pose (the verify step's re-ask)."""

    episode: Episode
    result: PipelineResult
    view: int | None = None
    pixel: tuple[float, float] | None = None
    target_base: np.ndarray | None = None
    target_world: np.ndarray | None = None
    stand_xy: tuple[float, float] | None = None
    stand_stage: str = "base_pose"
    pose_answer: Any = None
    feedback: str = ""
    alive: bool = True
    robot: RobotConfig = field(init=False)
    _grid: OccupancyGrid | None = field(default=None, repr=False)
    _grid_known: bool = field(default=False, repr=False)

    def __post_init__(self) -> None:
        self.robot = self.episode.robot_config  # looked up by name once per episode, not per use

    @property
    def selected(self) -> Observation:
        return self.episode.observations[self.view]

    def fail(self, stage: str, reason: str) -> None:
        self.alive, self.result.status, self.result.failed_stage, self.result.failure = (
            False,
            "failed",
            stage,
            reason,
        )

    def give_grid(self, grid: OccupancyGrid | None) -> None:
        """Use ``grid`` (the caller's map, or ``None``: no collision check) as the obstacle map."""
        self._grid, self._grid_known = grid, True

    def obstacle_grid(self) -> OccupancyGrid | None:
        """The obstacle map the pose checks use: the one given, else built once from the K depth views."""
        if not self._grid_known:
            views = [(o.depth, o.intrinsics, o.T_world_cam) for o in self.episode.observations]
            self.give_grid(grid_from_depth(views))
        return self._grid


class Step(abc.ABC):
    """One step of the pipeline's chain: ``run`` takes the batch of episodes still alive.

    ``name`` is the stage it runs; ``announces`` the name ``Pipeline.run_batch``'s progress callback
    hears as it starts (``None``: it starts unannounced). A step with settings of its own holds them
    as a frozen dataclass in ``config``."""

    name: ClassVar[str]

    def announces(self) -> str | None:
        return self.name

    @abc.abstractmethod
    def run(self, states: list[EpisodeState], context: StepContext) -> None: ...

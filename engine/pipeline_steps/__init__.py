"""The pipeline as a chain of steps, each a small object with its own config (``Step``).

``steps_for(config)`` composes the chain a ``PipelineConfig`` runs (``chain.py``); ``engine.pipeline``
builds one ``EpisodeState`` per episode and runs every step on the episodes still alive. Modules:
``state`` (the episode in flight, the ``Step`` interface), ``context`` (asking the model and the
stage record), ``answers`` (reading an answer, voting), and one module per step or pair of steps.
"""

from __future__ import annotations

from .affordance_snap import AffordanceSnap
from .affordance_zoom import AffordanceZoom, ZoomConfig
from .base_pose import BasePose, FloorPoint, StayInPlace
from .chain import pose_steps, steps_for
from .context import AskConfig, StepContext
from .grounding import Affordance, LastView, MergedViewAffordance, ViewSelection
from .heading import Heading, HeadingConfig, World
from .lifting import LiftConfig, Lifting
from .pose_checks import PoseRepair, VerifyPose
from .refinement import Refinement
from .state import EpisodeState, Reobserve, Step

__all__ = [
    "Affordance",
    "AffordanceSnap",
    "AffordanceZoom",
    "AskConfig",
    "BasePose",
    "EpisodeState",
    "FloorPoint",
    "Heading",
    "HeadingConfig",
    "LastView",
    "LiftConfig",
    "Lifting",
    "MergedViewAffordance",
    "PoseRepair",
    "Refinement",
    "Reobserve",
    "StayInPlace",
    "Step",
    "StepContext",
    "VerifyPose",
    "ViewSelection",
    "World",
    "ZoomConfig",
    "pose_steps",
    "steps_for",
]

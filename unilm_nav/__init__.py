"""UniLM-Nav's public Python API: import from here (``docs/own_robot.md``); every other module is private.

The parts live in their own folders (``engine/``, ``eval/``, ...), installed as ``unilm_nav.engine``
and so on (pyproject's ``package-dir``); this file only names the public objects. They are loaded on
first use (PEP 562), so ``import unilm_nav.engine`` or the CLI still import no model code, numpy
or MuJoCo through here.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# public name -> the module that defines it
_EXPORTS = {
    "Navigator": "unilm_nav.engine.api",
    "View": "unilm_nav.engine.api_inputs",
    "Tolerances": "unilm_nav.engine.api_inputs",
    "make_episode": "unilm_nav.engine.api_inputs",
    "Task": "unilm_nav.engine.episode",
    "Episode": "unilm_nav.engine.episode",
    "EpisodeError": "unilm_nav.engine.episode",
    "load_episode": "unilm_nav.engine.episode",
    "save_episode": "unilm_nav.engine.episode",
    "CameraIntrinsics": "unilm_nav.engine.geometry.camera",
    "PipelineResult": "unilm_nav.engine.pipeline_result",
    "NavGoal": "unilm_nav.engine.goal_message",
    "Stamp": "unilm_nav.engine.goal_message",
    "BackendError": "unilm_nav.engine.backends.base",
    "CheckpointError": "unilm_nav.checkpoints.resolve",
    "robot_names": "unilm_nav.engine.robots",
    "get_robot": "unilm_nav.engine.robots",
}
__all__ = [  # sorted; the same names as _EXPORTS (a test checks)
    "BackendError",
    "CameraIntrinsics",
    "CheckpointError",
    "Episode",
    "EpisodeError",
    "NavGoal",
    "Navigator",
    "PipelineResult",
    "Stamp",
    "Task",
    "Tolerances",
    "View",
    "get_robot",
    "load_episode",
    "make_episode",
    "robot_names",
    "save_episode",
]

if TYPE_CHECKING:  # for type checkers and IDEs; at run time __getattr__ imports on demand
    from unilm_nav.checkpoints.resolve import CheckpointError
    from unilm_nav.engine.api import Navigator
    from unilm_nav.engine.api_inputs import Tolerances, View, make_episode
    from unilm_nav.engine.backends.base import BackendError
    from unilm_nav.engine.episode import Episode, EpisodeError, Task, load_episode, save_episode
    from unilm_nav.engine.geometry.camera import CameraIntrinsics
    from unilm_nav.engine.goal_message import NavGoal, Stamp
    from unilm_nav.engine.pipeline_result import PipelineResult
    from unilm_nav.engine.robots import get_robot, robot_names


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(
            f"module 'unilm_nav' has no attribute {name!r}; public names: {', '.join(__all__)}"
        )
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

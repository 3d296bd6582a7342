"""Typed errors of the LeRobot dataset reader, each naming the dataset folder and the file, feature or flag.

All derive from :class:`LeRobotError`, a ``UserError``, so ``unilm-nav lerobot ...`` prints any of them as
one line with exit status 2; tests and callers can catch the precise kind.
"""

from __future__ import annotations

from pathlib import Path

from unilm_nav.errors import UserError


class LeRobotError(UserError, ValueError):
    """A dataset cannot give what was asked; ``dataset`` is its folder, ``where`` the file, feature or flag."""

    def __init__(self, dataset: str | Path, where: str, problem: str):
        self.dataset, self.where, self.problem = str(dataset), where, problem
        super().__init__(f"{self.dataset}: {where}: {problem}")


class DatasetFormatError(LeRobotError):
    """``meta/info.json`` or the episodes metadata is missing, malformed, or of a codebase version not read."""


class DatasetFileError(LeRobotError):
    """A data, metadata or video file is missing, corrupt, or resolves outside the dataset folder."""


class FeatureError(LeRobotError):
    """A named feature (``--rgb-key``, ``--depth-key``, a pose key) is missing, or of the wrong dtype or shape."""


class VideoDecodeError(LeRobotError):
    """A video file does not open or decode with OpenCV, or has no frame at a wanted timestamp."""

"""Typed errors of the bag reader, each naming the bag and the topic, frame or flag that is wrong.

All derive from :class:`BagError`, itself a ``UserError``, so ``unilm-nav bag ...`` prints any of them
as one line with exit status 2; tests and callers can catch the precise kind.
"""

from __future__ import annotations

from pathlib import Path

from unilm_nav.errors import UserError


class BagError(UserError, ValueError):
    """A bag cannot give what was asked; ``bag`` is its path, ``where`` the topic, frame or flag."""

    def __init__(self, bag: str | Path, where: str, problem: str):
        self.bag, self.where, self.problem = str(bag), where, problem
        super().__init__(f"{self.bag}: {where}: {problem}")


class BagTopicError(BagError):
    """A topic is missing, of another message type, or holds no message."""


class ImageEncodingError(BagError):
    """An image's encoding or compressed format is not one the reader decodes, or its bytes do not decode."""


class CameraInfoError(BagError):
    """No usable ``sensor_msgs/CameraInfo``: missing, no focal length, or of another image size."""


class TfLookupError(BagError):
    """No transform between two frames at a stamp: no path in the tf tree, or no sample near the stamp."""


class StampSyncError(BagError):
    """RGB and depth frames are not within the sync tolerance, or fewer synced frames than views asked."""

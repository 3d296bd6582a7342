"""The one error labellers raise: the scene cannot be labelled, with a short machine-readable reason."""

from __future__ import annotations

from unilm_nav.errors import UserError


class LabelError(UserError, ValueError):
    """A label cannot be satisfied. ``reason`` is a short key counted in shard manifests
    (e.g. ``"no_visible_view"``); ``detail`` says what was wrong in words."""

    def __init__(self, reason: str, detail: str = ""):
        self.reason, self.detail = reason, detail
        super().__init__(f"{reason}: {detail}" if detail else reason)

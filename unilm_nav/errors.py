"""The one base class of "this input is wrong" errors, below every part of the package.

Why a base class: the ``unilm-nav`` console script prints any ``UserError`` as one line naming the
file, field or flag, with exit status 2 and no traceback (``--debug`` or ``UNILM_NAV_DEBUG=1``
shows it). Each part keeps its own typed error (``EpisodeError``, ``BackendError``, ...) and derives
it from this one, so the script needs no list of them and a new part's errors are caught without
touching the script. This module imports nothing, so every layer may import it.
"""

from __future__ import annotations


class UserError(Exception):
    """An input (file, field, flag, checkpoint, run folder) is wrong; the message says which and why."""

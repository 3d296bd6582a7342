"""The lab's probes run on the same record sets and thread setting as the tuning tests (tests/conftest.py)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module", autouse=True)
def _one_thread(one_torch_thread):
    """``one_torch_thread`` (tests/conftest.py) for every module here."""
    yield

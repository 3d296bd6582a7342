"""The tuning tests run on one torch thread; their record sets are tests/conftest.py's."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module", autouse=True)
def _one_thread(one_torch_thread):
    """``one_torch_thread`` (tests/conftest.py) for every module here."""
    yield

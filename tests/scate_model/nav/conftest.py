"""Fixtures shared by the navigation tests."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _one_torch_thread(one_torch_thread: None) -> None:
    """Every navigation test runs on one torch thread (``tests/scate_model/conftest.py``)."""

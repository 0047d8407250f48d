"""Fixtures shared by the executor's unit tests."""

from __future__ import annotations

import pytest

from schemas.scene import load_scene
from services.executor.library import Library, load_or_build
from services.stack import REPO


@pytest.fixture(scope="session")
def library() -> Library:
    """The trajectory library of the bundled scene (from the cache ``make test`` builds first)."""
    return load_or_build(load_scene(), REPO / "run" / "cache")

"""Fixtures shared by the executor's unit tests."""

from __future__ import annotations

from typing import Any

import pytest

from schemas.scene import load_scene
from services.executor.library import Library, load_or_build
from services.executor.robot import SimUR5
from services.stack import REPO


@pytest.fixture(scope="session")
def library() -> Library:
    """The trajectory library of the bundled scene (from the cache ``make test`` builds first)."""
    return load_or_build(load_scene(), REPO / "run" / "cache")


def sim_geometry(sim: SimUR5) -> tuple[Any, ...]:
    """What a simulated arm's geometry answers where it stands: equal tuples, equal geometry."""
    position, rotation = sim.link_pose("prop")
    return (
        sim.human_clearance_m(),
        sim.self_collision(),
        tuple(sim.prop_position()),
        tuple(position),
        rotation.tobytes(),
    )

"""Arms sharing one pybullet world answer exactly as each in a world of its own, and an executor's
cells all share one: 30 cells cost a few MB, not 30 worlds (~28 MB each)."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.scene import load_scene
from services.executor.core import KinematicExecutor, UnknownPoint
from services.executor.library import Library
from services.executor.robot import SimUR5
from services.executor.ur5_core import UR5Executor
from services.executor.world import WorldPool
from tests.unit.conftest import sim_geometry

pytestmark = pytest.mark.unit
SCENE = load_scene()


def test_arms_sharing_a_world_answer_as_each_in_its_own(library: Library) -> None:
    pool = WorldPool()
    a, b = SimUR5(SCENE, pool=pool), SimUR5(SCENE, pool=pool)
    alone_a, alone_b = SimUR5(SCENE), SimUR5(SCENE)
    rng = np.random.default_rng(5)
    configurations = [library.configurations[p] for p in (2, 11, 12, 24)]
    for k in range(40):
        qa, qb = configurations[k % 4] + rng.normal(0.0, 0.05, 6), configurations[(k + 1) % 4]
        # moved by commands or placed: either way the next query finds the arm's own joints
        if k % 2:
            a.place(qa)
            alone_a.place(qa)
        else:
            a.servoJ(list(qa), time=0.008)
            alone_a.servoJ(list(qa), time=0.008)
        b.place(qb)
        alone_b.place(qb)
        assert sim_geometry(a) == sim_geometry(alone_a)  # b set the world's joints last
        assert sim_geometry(b) == sim_geometry(alone_b)
    assert a.client == b.client != alone_a.client and pool.worlds == 1
    a.release()
    assert pool.worlds == 1 and not a.has_world and b.has_world  # b still holds it
    b.close()
    assert pool.worlds == 0
    assert sim_geometry(a) == sim_geometry(alone_a) and pool.worlds == 1  # made again for a
    a.close()
    a.close()  # twice is harmless
    assert pool.worlds == 0
    alone_a.close()
    alone_b.close()


def _rss_mb() -> float:
    with open("/proc/self/status") as status:
        fields = dict(line.split(":", 1) for line in status)
    return int(fields["VmRSS"].split()[0]) / 1024


def test_an_executors_cells_share_one_world(library: Library) -> None:
    before = _rss_mb()
    robots = [UR5Executor(SCENE, library) for _ in range(30)]
    for robot in robots:
        robot.step(0.0, 2)
        robot.step(1 / 34, 11)
        robot.step(0.3, 11)  # clearance checks on the twin
    grown = _rss_mb() - before
    twins = [robot.arm.twin for robot in robots]
    assert all(t is not None and t.has_world for t in twins)
    assert len({t.client for t in twins if t is not None}) == 1
    driven = [robot.arm.robot for robot in robots]
    assert not any(isinstance(r, SimUR5) and r.has_world for r in driven)  # driven arms need none
    for robot in robots:
        robot.close()
    assert grown < 100.0, f"30 cells grew the process by {grown:.0f} MB"  # a world each: ~840 MB


def test_an_unknown_point_is_its_own_error_in_both_cores(library: Library) -> None:
    for robot in (UR5Executor(SCENE, library), KinematicExecutor(SCENE)):
        with pytest.raises(UnknownPoint, match="target 99 is not a point of the scene"):
            robot.step(0.0, 99)
        robot.step(1.0, 2)
        with pytest.raises(UnknownPoint):
            robot.step(2.0, 99)
        with pytest.raises(ValueError, match="before the previous") as err:
            robot.step(0.5, 2)
        assert not isinstance(err.value, UnknownPoint)  # a stamp going back is out of order
        if isinstance(robot, UR5Executor):
            robot.close()

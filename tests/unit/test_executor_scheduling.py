"""The executor's schedule of cells in time: restarts, the wall-clock estimate, the idle loop and
the heap of worlds to free (the wall times passed in); with a UR5 core as the service runs it, and
how a refused target is counted."""

from __future__ import annotations

import pytest

from schemas.codec import Rejection
from schemas.scene import load_scene
from services.executor.core import Event, KinematicExecutor, RobotSnapshot
from services.executor.fields import rejection
from services.executor.library import Library
from services.executor.scheduling import Schedule, Taken, restarted
from services.executor.ur5_core import UR5Executor

pytestmark = pytest.mark.unit
SCENE = load_scene()
FRAME_S = 1.0 / 34.0


def test_a_restart_is_an_earlier_lineage_and_an_earlier_session_time() -> None:
    previous = Taken(stamp=5.0, frame_seq=170, wall=0.0)
    assert restarted(previous, 0.0, 0)
    assert not restarted(previous, 0.0, 171)  # the lineage went on: the stamp alone is out of order
    assert not restarted(previous, 5.0, 0)  # the same session time is no restart
    assert not restarted(previous, 6.0, 171)


def test_the_session_time_now_is_the_last_targets_stamp_and_the_wall_since() -> None:
    schedule = Schedule(wall_clock=True, idle_release_s=3.0)
    first = schedule.arrive("c", 2.0, 10, wall=100.0)
    assert first.restarted_from is None and first.now_stamp is None  # nothing to estimate from
    schedule.taken("c", 2.0, 10, wall=100.0, runs_between=True)
    assert schedule.arrive("c", 2.2, 11, wall=100.25).now_stamp == pytest.approx(2.25)
    assert schedule.session_now("c", wall=100.25) == pytest.approx(2.25)
    # a restart: the previous target is said, and no estimate comes from its clock
    restart = schedule.arrive("c", 0.0, 0, wall=100.3)
    assert restart.restarted_from == Taken(2.0, 10, 100.0) and restart.now_stamp is None
    frames = Schedule(wall_clock=False, idle_release_s=3.0)
    frames.taken("c", 2.0, 10, wall=100.0, runs_between=True)
    assert frames.arrive("c", 2.1, 11, wall=101.0).now_stamp is None
    assert frames.session_now("c", wall=101.0) is None


def test_a_held_cell_leaves_the_loop_and_is_freed_once_when_its_target_is_old_enough() -> None:
    schedule = Schedule(wall_clock=True, idle_release_s=3.0)
    schedule.taken("c", 0.0, 0, wall=100.0, runs_between=True)
    schedule.taken("k", 0.0, 0, wall=100.0, runs_between=False)  # a kinematic cell: never in the loop
    assert schedule.running() == ("c",)
    schedule.settle("c", holding=False)  # still moving: stays
    assert schedule.running() == ("c",) and schedule.releases(wall=100.3) == ()
    schedule.settle("c", holding=True)
    assert schedule.running() == ()
    assert schedule.releases(wall=102.9) == () and not schedule.give_back()
    assert schedule.releases(wall=103.0) == ("c",)  # 3 s after its last target
    assert schedule.give_back() and not schedule.give_back()  # once per batch
    assert schedule.releases(wall=113.0) == ()  # freed once


def test_a_target_after_the_hold_requeues_the_cell_and_a_forgotten_one_is_skipped() -> None:
    schedule = Schedule(wall_clock=True, idle_release_s=3.0)
    schedule.taken("c", 0.0, 0, wall=100.0, runs_between=True)
    schedule.settle("c", holding=True)  # queued for 103.0
    schedule.taken("c", 2.0, 1, wall=102.0, runs_between=True)  # a new target: back in the loop
    assert schedule.running() == ("c",)
    schedule.settle("c", holding=True)  # held again: queued for 105.0
    assert schedule.releases(wall=103.5) == ()  # the entry for 103.0 is the old target's: skipped
    assert schedule.releases(wall=105.0) == ("c",)
    schedule.taken("d", 0.0, 0, wall=105.0, runs_between=True)
    schedule.settle("d", holding=True)
    schedule.forget("d", had_worlds=True)
    assert schedule.give_back()  # its worlds went with it
    assert schedule.releases(wall=200.0) == () and schedule.running() == ()
    schedule.forget("e", had_worlds=False)  # a kinematic cell: nothing to give back
    assert not schedule.give_back()


def test_in_frames_mode_a_cell_leaves_the_loop_at_once() -> None:
    schedule = Schedule(wall_clock=False, idle_release_s=1.0)
    schedule.taken("c", 0.0, 0, wall=100.0, runs_between=True)
    schedule.settle("c", holding=False)  # nothing moves between targets: out at once
    assert schedule.running() == ()
    assert schedule.releases(wall=101.0) == ("c",)


class _Served:
    """One UR5 cell as the executor service runs it: the schedule around the core, in the
    adapter's order (arrive, restart the clock, step, taken; the idle loop between)."""

    def __init__(self, library: Library, wall_clock: bool) -> None:
        self.schedule = Schedule(wall_clock, idle_release_s=10.0)
        self.robot = UR5Executor(SCENE, library)
        self.wall = 100.0
        self.restarts = 0

    def target(self, seq: int, stamp: float, point: int) -> RobotSnapshot:
        arrival = self.schedule.arrive("c", stamp, seq, self.wall)
        if arrival.restarted_from is not None:
            self.restarts += 1
            self.robot.restart_clock(stamp)
        snap = self.robot.step(stamp, point, arrival.now_stamp)
        self.schedule.taken("c", stamp, seq, self.wall, runs_between=True)
        return snap

    def tick(self, seconds: float) -> list[Event]:
        self.wall += seconds
        events: list[Event] = []
        for cell in self.schedule.running():
            now = None if self.robot.holding else self.schedule.session_now(cell, self.wall)
            if now is not None:
                events += self.robot.advance(now)
            self.schedule.settle(cell, self.robot.holding)
        return events


def test_restarted_frames_are_held_then_followed_not_refused(library: Library) -> None:
    served = _Served(library, wall_clock=False)
    for k in range(60):
        served.target(k, 1.0 + k * FRAME_S, 2 if k < 5 else 11)
    snap = served.target(0, 0.0, 11)  # the tracker began again: frame 0, session time 0
    after = served.target(1, FRAME_S, 11)
    assert served.restarts == 1
    assert [e.kind for e in snap.events][:2] == ["hold", "resume"]  # as after a stale gap
    assert after.moving  # then on along the new session clock
    served.robot.close()


def test_in_real_time_a_target_delayed_past_the_timeout_is_not_acted_on(library: Library) -> None:
    served = _Served(library, wall_clock=True)
    served.target(0, 0.0, 2)
    served.wall += FRAME_S
    served.target(1, FRAME_S, 11)
    held = [e.kind for _ in range(50) for e in served.tick(0.02)]  # 1 s between targets
    assert held == ["hold"]  # at the stale timeout, by the idle loop
    late = served.target(2, 2 * FRAME_S, 11)  # stamped ~1 s before the session time now
    assert late.events == () and not late.moving  # stale when it came: no resume, no motion
    fresh = served.target(3, FRAME_S + 1.0, 11)
    assert [e.kind for e in fresh.events][:1] == ["resume"]
    served.robot.close()


def test_an_unknown_point_is_counted_as_such_and_a_stamp_going_back_as_out_of_order(
    library: Library,
) -> None:
    assert Rejection.UNKNOWN_POINT == "unknown_point" and Rejection.OUT_OF_ORDER == "out_of_order"
    for robot in (UR5Executor(SCENE, library), KinematicExecutor(SCENE)):
        robot.step(1.0, 2)
        refused = []
        for stamp, point in ((1.1, 99), (0.9, 11)):  # no point 99 in the scene; then back in time
            with pytest.raises(ValueError) as err:
                robot.step(stamp, point)
            refused.append(rejection(err.value))
        assert refused == [Rejection.UNKNOWN_POINT, Rejection.OUT_OF_ORDER]
        if isinstance(robot, UR5Executor):
            robot.close()

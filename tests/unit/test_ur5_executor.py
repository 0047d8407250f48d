"""The UR5 executor core: the paper's `complete` semantics, time from the stamps, stale targets,
protective stop."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from schemas.scene import load_scene
from services.executor.core import Event
from services.executor.library import Library, Limits
from services.executor.ur5_core import PERIOD_S, UR5Executor

pytestmark = pytest.mark.unit
SCENE = load_scene()
FRAME_S = 1.0 / 34.0


def play(
    executor: UR5Executor, targets: list[tuple[float, int]], until: float
) -> list[tuple[float, str, int | None, int | None]]:
    """Frames every 1/34 s; the target at each frame is the latest detection (STA-like input)."""
    events: list[tuple[float, str, int | None, int | None]] = []
    k, current = 0, targets[0][1]
    pending = list(targets)
    while k * FRAME_S <= until:
        t = k * FRAME_S
        while pending and pending[0][0] <= t:
            current = pending.pop(0)[1]
        snap = executor.step(t, current)
        events += [(t, e.kind, e.point_from, e.point_to) for e in snap.events]
        k += 1
    return events


def test_complete_finishes_the_segment_then_goes_to_the_latest_target(library: Library) -> None:
    # the paper's §VI-A.2 STA detections on 2→11 (times in s): 12 at 6.3, 6, 8, 9, 10, then 11 at 7.63
    detections = [(0.0, 2), (6.3, 12), (6.4, 6), (6.84, 8), (7.22, 9), (7.43, 10), (7.63, 11)]
    executor = UR5Executor(SCENE, library)
    events = play(executor, detections, 16.0)
    starts = [(a, b) for _, kind, a, b in events if kind == "segment_start"]
    assert starts == [(2, 12), (12, 11)]  # 6, 8, 9, 10 were dropped, as in the paper
    arrivals = {b: t for t, kind, _, b in events if kind == "arrived"}
    assert arrivals[12] == pytest.approx(6.3 + library.segment(2, 12).duration_s, abs=2 * FRAME_S)
    assert arrivals[11] == pytest.approx(arrivals[12] + library.segment(12, 11).duration_s, abs=2 * FRAME_S)
    executor.close()


def test_the_motion_depends_on_the_stamps_not_on_how_often_they_come(library: Library) -> None:
    every, sparse = UR5Executor(SCENE, library), UR5Executor(SCENE, library)
    for k in range(0, 60):
        snap = every.step(k * FRAME_S, 2 if k == 0 else 11)
        if k % 3 == 0 or k in (1, 59):  # fewer frames, the same target changes at the same stamps
            other = sparse.step(k * FRAME_S, 2 if k == 0 else 11)
    assert snap.joints is not None and other.joints is not None
    assert np.allclose(snap.joints, other.joints, atol=1e-12)
    every.close()
    sparse.close()


def test_a_stale_target_stops_the_robot_within_the_timeout(library: Library) -> None:
    executor = UR5Executor(SCENE, library, stale_timeout_s=0.5)
    executor.step(0.0, 2)
    executor.step(FRAME_S, 11)  # starts 2→11 (a long segment)
    reference = UR5Executor(SCENE, library, stale_timeout_s=10.0)
    reference.step(0.0, 2)
    reference.step(FRAME_S, 11)
    stale = reference.step(FRAME_S + 0.5, 11)  # where it is when the target goes stale
    snap = executor.step(3.0, 11)  # the next target comes 3 s later
    kinds = [e.kind for e in snap.events]
    assert kinds[:2] == ["hold", "resume"]
    # it stopped at the timeout, decelerating from there (stopJ at 2 rad/s²: at most v²/2a further)
    assert stale.joint_velocities is not None
    braking = np.abs(stale.joint_velocities).max() ** 2 / (2 * 2.0)
    moved = np.abs(np.array(snap.joints) - np.array(stale.joints)).max()
    assert moved <= braking * 1.01 + 1e-9
    assert np.abs(np.array(reference.step(3.0, 11).joints) - np.array(stale.joints)).max() > 5 * braking
    assert executor.hold_if_stale(3.0 + 0.6)[0].kind == "hold"
    executor.close()
    reference.close()


def test_a_protective_stop_keeps_the_robot_out_of_the_clearance(library: Library) -> None:
    executor = UR5Executor(SCENE, library)
    executor.step(0.0, 12)
    executor.arm.min_clearance_m = 0.12  # point 12 itself is 0.104 m from the sphere: the way there is not
    snap = executor.step(FRAME_S, 2)
    executor.arm.min_clearance_m = 0.2
    snaps = [executor.step(FRAME_S * k, 2) for k in range(2, 20)]
    kinds = [e.kind for s in [snap, *snaps] for e in s.events]
    assert "protective_stop" in kinds
    assert snaps[-1].joint_velocities is not None
    assert not snaps[-1].moving and np.allclose(snaps[-1].joint_velocities, 0.0)
    assert PERIOD_S == pytest.approx(0.008)
    executor.close()


def test_preempt_reaches_a_changed_target_sooner_than_complete(library: Library) -> None:
    detections = [(0.0, 2), (0.1, 11), (1.0, 3)]  # heading for 11, the person turns to 3
    arrival = {}
    for mode in ("complete", "preempt"):
        executor = UR5Executor(SCENE, library, mode=mode)
        events = play(executor, detections, 20.0)
        arrival[mode] = next(t for t, kind, _, b in events if kind == "arrived" and b == 3)
        starts = [(a, b) for _, kind, a, b in events if kind == "segment_start"]
        if mode == "preempt":
            assert starts[:2] == [(2, 11), (None, 3)]  # replanned from where it was
        else:
            assert starts == [(2, 11), (11, 3)]
        executor.close()
    print(f"\narrived at 3: complete {arrival['complete']:.2f} s, preempt {arrival['preempt']:.2f} s")
    assert arrival["preempt"] < arrival["complete"] - 0.5, arrival


def test_a_preempting_trajectory_keeps_the_zone_speed_and_the_joint_limits(library: Library) -> None:
    from services.executor.library import online_segment, peak_tcp_speed
    from services.executor.robot import SimUR5

    seg = library.segment(2, 24)
    k = len(seg.t) // 3
    q, qd = seg.q[k], (seg.q[k + 1] - seg.q[k - 1]) / (seg.t[k + 1] - seg.t[k - 1])
    sim = SimUR5(SCENE)
    found = online_segment(SCENE, sim, q, qd, 11, library.configurations, 0.25, Limits())
    sim.close()
    assert not isinstance(found, str), found
    assert peak_tcp_speed(SCENE, found.t, found.q) <= 0.25 + 1e-9
    assert (np.abs(np.diff(found.q, axis=0)) / np.diff(found.t)[:, None]).max() <= np.radians(180) + 1e-9
    assert np.allclose(found.q[-1], library.configurations[11], atol=1e-6)


def test_a_protective_stop_brakes_before_the_clearance_not_inside_it(library: Library) -> None:
    from services.executor.robot import SimUR5

    executor = UR5Executor(SCENE, library)
    executor.step(0.0, 2)
    executor.arm.min_clearance_m = 0.11  # point 12 itself is 0.104 m away: the arm must stop short of it
    probe = SimUR5(SCENE)
    closest, kinds = np.inf, []
    for k in range(1, 120):
        snap = executor.step(k * FRAME_S, 12)
        kinds += [e.kind for e in snap.events]
        probe.place(list(snap.joints or ()))
        closest = min(closest, probe.human_clearance_m())
    probe.close()
    executor.close()
    assert "protective_stop" in kinds
    assert closest >= 0.11  # braking included: the check looks as far ahead as the stop needs


def test_the_wall_clock_loop_moves_the_arm_as_the_frames_do_and_takes_late_targets(library: Library) -> None:
    by_frames, by_wall = UR5Executor(SCENE, library), UR5Executor(SCENE, library)
    by_frames.step(0.0, 2)
    by_wall.step(0.0, 2)
    servo_calls = 0
    for k in range(1, 40):
        stamp = k * FRAME_S
        for period in range(1, 4):  # the adapter's 125 Hz ticks between two frames
            now = (k - 1) * FRAME_S + period * PERIOD_S
            if now < stamp:
                by_wall.advance(now)
                servo_calls += 1
        a, b = by_frames.step(stamp, 11), by_wall.step(stamp, 11)
    assert a.joints is not None and b.joints is not None
    assert np.allclose(a.joints, b.joints, atol=1e-12) and servo_calls > 100
    by_wall.advance(40 * FRAME_S + 0.01)  # the wall clock ran past the next frame's stamp
    late = by_wall.step(40 * FRAME_S, 11)  # ... whose target still applies, now
    assert late.target == 11
    with pytest.raises(ValueError, match="before the previous target"):
        by_wall.step(30 * FRAME_S, 11)
    by_frames.close()
    by_wall.close()


def test_delayed_targets_in_real_time_apply_in_order_and_a_stale_one_is_not_acted_on(
    library: Library,
) -> None:
    """A link that delays targets: each late one applies at once (not refused because the one
    before it was applied late); one older than the timeout when it comes moves nothing."""
    arm = UR5Executor(SCENE, library)
    arm.step(0.0, 2)
    arm.step(FRAME_S, 11)  # moving towards 11
    arm.advance(0.2)  # the wall clock runs on: the next targets come 0.1–0.15 s late
    for k in range(2, 6):
        arm.step(k * FRAME_S, 11)  # all applied, none refused
    arm.advance(1.2)  # the wall clock: 1.2 s; the arm held at the stale timeout (0.5 s after 0.2)
    moved = arm.step(6 * FRAME_S, 11, now_stamp=1.2)  # ~1 s old when it comes: stale
    assert moved.moving is False
    joints = moved.joints
    again = arm.step(7 * FRAME_S, 11, now_stamp=1.25)
    assert again.joints == joints and not again.events  # still stale: no motion, one hold only
    fresh = arm.step(1.2, 11, now_stamp=1.26)
    assert [e.kind for e in fresh.events][:1] == ["resume"]
    arm.advance(1.5)
    assert arm.step(1.5, 11).joints != joints  # a fresh target moves it again
    arm.close()


def _own_path_m(segment: object) -> float:
    from services.executor.library import tcp_positions

    tcp = tcp_positions(SCENE, segment.q)  # type: ignore[attr-defined]
    return float(np.linalg.norm(np.diff(tcp, axis=0), axis=1).sum())


def test_events_carry_their_control_period_and_the_prop_path_is_summed(library: Library) -> None:
    executor = UR5Executor(SCENE, library)
    snaps, stamps = [], []
    for k in range(0, int(9.0 / FRAME_S)):
        stamps.append(k * FRAME_S)
        snaps.append(executor.step(k * FRAME_S, 2 if k * FRAME_S < 0.5 else 12))
    executor.close()
    events = [(stamp, e) for stamp, s in zip(stamps, snaps, strict=True) for e in s.events]
    start = next((stamp, e) for stamp, e in events if e.kind == "segment_start")
    arrived = next((stamp, e) for stamp, e in events if e.kind == "arrived")
    segment = library.segment(2, 12)
    # an event happens in a control period no later than the frame that reports it, in order
    assert all(event.at is not None for _, event in events)
    ats = [float(event.at or 0.0) for _, event in events]
    assert all(at <= stamp + 1e-9 for (stamp, _), at in zip(events, ats, strict=True))
    assert ats == sorted(ats)
    started_at, arrived_at = float(start[1].at or 0.0), float(arrived[1].at or 0.0)
    assert started_at == pytest.approx(start[0], abs=PERIOD_S) and start[1].via == segment.via == ()
    assert arrived_at == pytest.approx(started_at + segment.duration_s, abs=PERIOD_S + 1e-9)
    assert arrived[0] - FRAME_S < arrived_at <= arrived[0] + 1e-9
    # the prop's path: nothing at rest, then the segment's own length (≥ the straight line)
    assert all(s.prop_path_m is not None for s in snaps)
    paths = [float(s.prop_path_m or 0.0) for s in snaps]
    assert paths[0] == 0.0 and all(b >= a for a, b in itertools.pairwise(paths))
    done = paths[-1]
    straight = float(np.linalg.norm(np.subtract(SCENE.point(12).position, SCENE.point(2).position)))
    assert done >= straight - 1e-9
    assert done == pytest.approx(_own_path_m(segment), rel=0.02)
    assert all(s.prop_path_m == done for s in snaps[-5:])  # at rest it stays


def test_a_segment_routed_by_way_of_a_safe_point_says_so(library: Library) -> None:
    segment = library.segment(1, 14)
    assert segment.via == (20,)
    executor = UR5Executor(SCENE, library)
    executor.step(0.0, 1)
    started = executor.step(FRAME_S, 14).events
    assert [(e.kind, e.via) for e in started] == [("segment_start", (20,))]
    k, snap = 2, None
    while k * FRAME_S < segment.duration_s + 0.5:
        snap = executor.step(k * FRAME_S, 14)
        k += 1
    executor.close()
    assert snap is not None and not snap.moving
    straight = float(np.linalg.norm(np.subtract(SCENE.point(14).position, SCENE.point(1).position)))
    assert snap.prop_path_m is not None and snap.prop_path_m > straight * 1.05  # the detour shows
    assert snap.prop_path_m == pytest.approx(_own_path_m(segment), rel=0.02)


def test_a_preempting_segment_has_no_route_and_a_stop_adds_its_braking(library: Library) -> None:
    executor = UR5Executor(SCENE, library, mode="preempt")
    events: list[Event] = []
    for k in range(0, 200):
        t = k * FRAME_S
        snap = executor.step(t, 2 if t < 0.1 else 11 if t < 1.0 else 3)
        events += snap.events
    executor.close()
    preempting = [e for e in events if e.kind == "segment_start" and e.point_from is None]
    assert preempting and all(e.via == () for e in preempting)
    # the stale stop: the path goes on by the braking distance, then stays
    stopper = UR5Executor(SCENE, library)
    stopper.step(0.0, 2)
    stopper.step(FRAME_S, 11)
    moving = stopper.step(0.4, 11)
    held = stopper.step(2.0, 11)
    assert held.events[0].kind == "hold" and held.events[0].at == pytest.approx(0.4 + 0.5, abs=PERIOD_S)
    assert held.prop_path_m is not None and moving.prop_path_m is not None
    assert held.prop_path_m > moving.prop_path_m
    assert (stopper.step(2.5, 11).prop_path_m or 0.0) > held.prop_path_m  # planned from there, on again
    stopper.close()


@pytest.mark.parametrize("mode", ["complete", "preempt"])
def test_the_clearance_certifier_changes_no_decision(
    library: Library, monkeypatch: pytest.MonkeyPatch, mode: str
) -> None:
    """The same joints, events and stops with every clearance check made in pybullet."""
    from services.executor.robot import ClearanceBound

    detections = [(0.0, 2), (0.1, 11), (1.0, 3), (2.5, 12), (3.0, 24), (4.5, 1), (6.0, 14)]

    def run() -> tuple[list[tuple[float, str, int | None, int | None]], np.ndarray]:
        executor = UR5Executor(SCENE, library, mode=mode)  # type: ignore[arg-type]
        executor.step(0.0, 2)
        executor.arm.min_clearance_m = 0.09
        events = play(executor, detections, 9.0)
        joints = np.array(executor.step(9.0, 14).joints)
        executor.close()
        return events, joints

    certified = run()
    monkeypatch.setattr(ClearanceBound, "MARGIN_M", float("inf"))  # nothing is certified
    measured = run()
    assert certified[0] == measured[0]
    assert np.array_equal(certified[1], measured[1])
    assert any(kind == "protective_stop" for _, kind, _, _ in certified[0]) or mode == "preempt"


def test_the_kinematic_stand_in_stamps_its_events_and_sums_its_moves() -> None:
    from services.executor.core import KinematicExecutor

    executor = KinematicExecutor(SCENE, speed_m_s=0.25)
    executor.step(0.0, 2)
    snaps = [executor.step(k * 0.1, 11) for k in range(1, 80)]
    events = [(k, e) for k, s in enumerate(snaps, 1) for e in s.events]
    assert all(e.at == pytest.approx(k * 0.1) for k, e in events)
    straight = float(np.linalg.norm(np.subtract(SCENE.point(11).position, SCENE.point(2).position)))
    assert snaps[-1].prop_path_m == pytest.approx(straight, abs=1e-9)


def test_cell_modes_pick_each_cells_mode_from_the_command_line() -> None:
    from pydantic import ValidationError

    from services.executor.settings import ExecutorSettings
    from services.runtime.settings import parse_settings

    for argv in (
        ["--cell-modes", '{"*-preempt-*": "preempt", "lab-*": "complete"}'],
        ["--cell-modes", "*-preempt-*=preempt,lab-*=complete"],
        ["--cell-modes", "*-preempt-*=preempt", "--cell-modes", "lab-*=complete"],
    ):
        settings = parse_settings(ExecutorSettings, [*argv, "--cell", "*", "--mode", "preempt"])
        assert settings.cell_modes == {"*-preempt-*": "preempt", "lab-*": "complete"}
        assert settings.mode_of("s1-preempt-3") == "preempt"
        assert settings.mode_of("lab-preempt-1") == "preempt"  # both match: the first wins
        assert settings.mode_of("lab-2") == "complete"
        assert settings.mode_of("other") == "preempt"  # no match: ``mode``
    assert parse_settings(ExecutorSettings, []).mode_of("any") == "complete"
    with pytest.raises(ValidationError, match="'quick'"):
        parse_settings(ExecutorSettings, ["--cell-modes", '{"a*": "quick"}'])

"""The UR5 executor core: the paper's `complete` semantics, time from the stamps, stale targets,
protective stop."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.scene import load_scene
from services.executor.library import Library, Limits, load_or_build
from services.executor.ur5_core import PERIOD_S, UR5Executor
from services.stack import REPO

pytestmark = pytest.mark.unit
SCENE = load_scene()
FRAME_S = 1.0 / 34.0


@pytest.fixture(scope="module")
def library() -> Library:
    return load_or_build(SCENE, REPO / "run" / "cache")


def play(
    executor: UR5Executor, targets: list[tuple[float, int]], until: float
) -> list[tuple[float, str, int | None, int | None]]:
    """Frames every 1/34 s; the target at each frame is the latest detection (STA-like input)."""
    events = []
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
    executor.min_clearance_m = 0.12  # point 12 itself is 0.104 m from the sphere: the way there is not
    snap = executor.step(FRAME_S, 2)
    executor.min_clearance_m = 0.2
    snaps = [executor.step(FRAME_S * k, 2) for k in range(2, 20)]
    kinds = [e.kind for s in [snap, *snaps] for e in s.events]
    assert "protective_stop" in kinds
    assert not snaps[-1].moving and np.allclose(snaps[-1].joint_velocities, 0.0)
    assert PERIOD_S == pytest.approx(0.008)
    executor.close()


def test_preempt_reaches_a_changed_target_sooner_than_complete(library: Library) -> None:
    detections = [(0.0, 2), (0.1, 11), (1.0, 3)]  # heading for 11, the person turns to 3
    arrival = {}
    for mode in ("complete", "preempt"):
        executor = UR5Executor(SCENE, library, mode=mode)  # type: ignore[arg-type]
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
    executor.min_clearance_m = 0.11  # point 12 itself is 0.104 m away: the arm must stop short of it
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
    assert np.allclose(a.joints, b.joints, atol=1e-12) and servo_calls > 100
    by_wall.advance(40 * FRAME_S + 0.01)  # the wall clock ran past the next frame's stamp
    late = by_wall.step(40 * FRAME_S, 11)  # ... whose target still applies, now
    assert late.target == 11
    with pytest.raises(ValueError, match="before the previous target"):
        by_wall.step(30 * FRAME_S, 11)
    by_frames.close()
    by_wall.close()

"""kill -9 each service in turn under supervisord during a real-time replay: supervisord restarts
it and the pipeline degrades as designed (selector fallback, executor hold, recorder prefix)."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from schemas import keys
from schemas.codec import decode
from schemas.messages import TrackerFrame
from services.dataio.mcap_files import read_messages
from services.executor.library import Limits
from services.executor.ur5_arm import STOP_DECEL_RAD_S2
from services.kinematics import ur5
from services.stack import free_endpoint
from tests.conftest import wait_until
from tests.faults.helpers import FRAME_S, SERVICES, Supervised, Watcher

pytestmark = pytest.mark.faults
STALE_S = 0.5
MIN_CLEARANCE_M = 0.05
SECOND = round(1 / FRAME_S)  # messages in a second of the replay's frames


def frames_in(path: Path) -> list[int]:
    key = keys.TRACKER_FRAME.key("cell0")
    return [decode(m.payload, TrackerFrame).seq for m in read_messages(path) if m.topic == key]


def back_at_work(w: Watcher, service: str, killed: float, back: float) -> tuple[Callable[[], bool], str]:
    """What the checks below need of ``service``'s restart before the next kill, and its name."""
    if service == "predictor":  # predictions resumed after the new one's warm-up (≤ 1 s)
        return (
            lambda: sum(not d.fallback for d in w.decision_msgs() if d.frame_wall > back + 1.0) >= SECOND,
            "a second of predicted decisions from 1 s after the predictor's token",
        )
    if service == "selector":  # the executor resumed on the new selector's targets

        def resumed() -> bool:
            resumes = [e.pub_wall for e in w.event_msgs() if e.event == "resume" and e.pub_wall > killed]
            return bool(resumes) and sum(s.pub_wall > resumes[0] for s in w.state_msgs()) >= SECOND

        return resumed, "a second of robot states after the executor's resume"
    if service == "executor":
        return (
            lambda: sum(s.pub_wall > back for s in w.state_msgs()) >= SECOND,
            "a second of states from the new executor",
        )
    if service == "recorder":  # the new file has frames before the bridge is killed

        def recording() -> bool:
            try:
                return w.status("recorder").messages_in.get(keys.TRACKER_FRAME.suffix, 0) >= SECOND
            except AssertionError:  # no status reply in time: ask again
                return False

        return recording, "a second of frames taken by the new recorder"
    # the bridge: states again, from its new replay
    return lambda: sum(s.at > back for s in w.states) >= SECOND, "states after the bridge"


def test_kill_9_each_service_under_supervisord(tmp_path: Path) -> None:
    endpoint = free_endpoint()
    sup = Supervised(tmp_path / "run", endpoint, "--pacing realtime --loop")
    watch: Watcher | None = None
    kills: dict[str, tuple[float, float]] = {}  # service → (killed at, token up again at)
    try:
        wait_until(lambda: sup.pid("router") > 0, 30, "the router running", interval=0.1)
        watch = Watcher(endpoint)
        w = watch
        wait_until(lambda: set(SERVICES) <= w.alive(), 90, "every service's token", interval=0.1)
        wait_until(
            lambda: sum(not d.fallback for d in w.decision_msgs()[-40:]) >= 30, 60, "predicted decisions"
        )
        wait_until(lambda: len(w.states) >= SECOND, 30, "a second of robot states")
        for service in SERVICES:
            pid = sup.wait_pid(service)
            killed = time.time()
            os.kill(pid, signal.SIGKILL)
            wait_until(lambda: w.token_up_after(service, killed) is not None, 60, f"{service} back")  # noqa: B023
            back = w.token_up_after(service, killed)
            assert back is not None and sup.pid(service) not in (0, pid)
            kills[service] = (killed, back)
            print(f"\n{service}: killed, token back after {back - killed:.2f} s (new pid {sup.pid(service)})")
            condition, what = back_at_work(w, service, killed, back)
            wait_until(condition, 30, what, interval=0.1)
        # the pipeline runs on after the bridge's restart (waited for above)
        bridge_back = kills["tracker_bridge"][1]
        first_state = min(s.at for s in w.states if s.at > bridge_back)
        print(f"tracker_bridge back: first robot state {first_state - bridge_back:.2f} s after its token")
    finally:
        if watch is not None:
            watch.close()
        sup.stop()

    decisions = watch.decision_msgs()
    states = watch.state_msgs()
    events = watch.event_msgs()

    # -- predictor: fallback within a frame, one decision per frame, predictions again after --
    killed, back = kills["predictor"]
    after_kill = [d for d in decisions if d.frame_wall > killed and d.frame_wall < kills["selector"][0]]
    outage = [d for d in after_kill if d.frame_wall < back]
    late_predictions = sum(1 for d in outage if not d.fallback)
    reasons = {d.fallback_reason for d in outage if d.fallback}
    print(
        f"predictor outage: {len(outage)} frames, {late_predictions} decided on a prediction after the"
        f" kill, fallback reasons {reasons}"
    )
    assert late_predictions <= 1, [(d.frame_seq, d.fallback_reason) for d in outage[:5]]
    # no predictor (or its deadline); just as its token comes back, the restarted one's window is
    # still filling ("prediction_not_valid"), or on a slow machine it has not answered yet: its token
    # with nothing behind it ("predictor_silent", the selector's name for that since issue 13)
    assert all(
        d.fallback_reason
        and {"no_predictor", "deadline", "prediction_not_valid", "predictor_silent"}
        & set(d.fallback_reason.split("; "))
        for d in outage
        if d.fallback
    ), reasons
    seqs = [d.frame_seq for d in after_kill]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "one decision per frame through the outage"
    resumed = [d for d in after_kill if d.frame_wall > back + 1.0]
    assert resumed and sum(not d.fallback for d in resumed) >= 0.9 * len(resumed), "predictions resumed"
    first_pred = next(d for d in after_kill if d.frame_wall > back and not d.fallback)
    print(
        f"predictor back: first decision on a prediction {first_pred.frame_wall - back:.2f} s after its token"
    )

    # -- selector: the executor holds within the stale timeout (+ a frame), then nothing moves --
    killed, back = kills["selector"]
    last_target = max((d for d in decisions if d.pub_wall < killed), key=lambda d: d.pub_wall)
    hold = next(e for e in events if e.event == "hold" and e.pub_wall > last_target.pub_wall)
    hold_delay = hold.pub_wall - last_target.pub_wall
    print(f"selector killed: executor hold {hold_delay * 1e3:.0f} ms after the last target")
    # on the targets' own clock the hold is exact (below); on the wall the executor's idle tick
    # shares 2 cores with supervisord starting a new selector, so it may come a little late
    assert STALE_S - 0.05 <= hold_delay <= STALE_S + FRAME_S + 0.15, hold_delay
    assert hold.at_stamp is not None and abs(hold.at_stamp - (last_target.stamp + STALE_S)) < 0.02
    before = max((s for s in states if s.pub_wall < killed), key=lambda s: s.pub_wall)
    # nothing from the old selector's targets after the hold; the next state answers the new one's
    assert not [s for s in states if s.pub_wall >= hold.pub_wall and s.frame_wall < killed]
    resumed_state = min((s for s in states if s.pub_wall > hold.pub_wall), key=lambda s: s.pub_wall)
    assert before.joints is not None and resumed_state.joints is not None
    drift = max(abs(a - b) for a, b in zip(before.joints, resumed_state.joints, strict=True))
    path = (resumed_state.prop_path_m or 0.0) - (before.prop_path_m or 0.0)
    print(
        f"last state before the kill to the first after the hold: joints moved at most {drift:.4f} rad,"
        f" prop {path:.3f} m"
    )
    assert any(e.event == "resume" and e.pub_wall > hold.pub_wall for e in events)
    # nothing moves while held (the executor publishes no state between targets, so its events and
    # the next state tell): no start, arrival or stop until the resume on the new selector's target
    after_hold = events[events.index(hold) + 1 :]
    assert after_hold[0].event == "resume", [(e.event, e.detail) for e in after_hold[:3]]
    # ... the arm at rest when that target comes ...
    assert resumed_state.joint_velocities is not None
    assert all(v == 0.0 for v in resumed_state.joint_velocities), resumed_state.joint_velocities
    # ... and the prop no further on than it could go until the hold at the TCP speed limit (Vm),
    # braking from it included (the fastest joint at most at full speed, decelerated at stopJ's)
    moving_s = (hold.at_stamp - before.stamp) + FRAME_S
    braking_m = Limits().vm_m_s * (ur5.JOINT_SPEED_RAD_S / STOP_DECEL_RAD_S2) / 2
    assert 0.0 <= path <= 1.05 * (Limits().vm_m_s * moving_s + braking_m), (path, moving_s)

    # -- executor: states again after its restart; never closer to the person than the clearance --
    killed, back = kills["executor"]
    assert any(s.pub_wall > back for s in states)
    assert min(s.human_distance_m for s in states) >= MIN_CLEARANCE_M

    # -- recorder: the killed file is readable and prefix-complete; the new one goes on --
    files = sorted((tmp_path / "run" / "recordings").glob("*.mcap"), key=lambda p: p.stat().st_mtime)
    assert len(files) == 2, files
    first, second = frames_in(files[0]), frames_in(files[1])
    assert first and second
    assert first == list(range(first[0], first[0] + len(first))), "nothing lost it had received"
    # the second file starts with the bridge still running (its own restart comes after)
    lost = second[0] - first[-1] - 1
    killed, back = kills["recorder"]
    print(
        f"recorder: first file {len(first)} frames (seq {first[0]}..{first[-1]}), second starts at"
        f" {second[0]}: {lost} frames not recorded ({lost * FRAME_S:.2f} s; down for"
        f" {back - killed:.2f} s)"
    )
    # every message is flushed as it is written: only the frames of its downtime are missing
    assert 0 <= lost <= ((back - killed) + 0.3) / FRAME_S

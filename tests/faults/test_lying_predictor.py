"""A stalled or lying predictor cannot stall the robot (issue 13, item 8), through the real router,
tracker bridge and selector, replaying 8 s of a real reach at 34 Hz.

The review's attacker has the predictor's password. (a) It declares the predictor's liveliness
token for the cell and publishes nothing: the selector used to wait the whole deadline on every
frame (p50 1.3 → 22.5 ms) and, with ``deadline_ms = 0``, decided nothing while the token lived.
(b) It answers every frame with a forged prediction: the hand far away, the stamp of another time,
the ``frame_seq`` of another frame, and a flood of far-future ones: none may steer a decision.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from schemas import keys
from schemas.messages import HandPrediction, TargetDecision, TrackerFrame, Vec3
from schemas.scene import DEFAULT_SCENE, load_scene
from services.dataio.samples import TrackerSample
from services.dataio.sessions import SESSIONS_DIR, TrialRecord, load_session, write_session
from services.runtime import Node, Received, ServiceSettings
from services.selector.core import Inputs, strategy_stc, strategy_std
from services.selector.pairing import MAX_BEHIND
from services.stack import Stack
from tests.conftest import processes, unique_cell, wait_until
from tests.faults.helpers import FRAME_S, Watcher

pytestmark = pytest.mark.faults
SCENE = load_scene(DEFAULT_SCENE)
WINDOW_S = (4.0, 12.0)  # of trial 0 (2→11): rest on 2, the reach at 5.3–7.9 s, rest on 11
_P1 = SCENE.point(1).position
FAR: Vec3 = (_P1[0] - 2.0, _P1[1], _P1[2])  # 2 m beyond point 1
STAMP_PHASE, SEQ_PHASE = 160, 215  # forged: far hand before frame 120, wrong stamp before 160, then seq


def short_session(path: Path) -> tuple[Path, int]:
    frames = [f for f in load_session(SESSIONS_DIR / "real" / "kinesis-cc25.mcap").frames if f.trial == 0]
    t0 = frames[0].stamp
    kept = [f for f in frames if WINDOW_S[0] <= f.stamp - t0 < WINDOW_S[1]]
    samples = [
        TrackerSample(t=f.stamp - kept[0].stamp, hand=f.hand, hand_velocity=f.hand_velocity) for f in kept
    ]
    trial = TrialRecord(samples, 2, 11, "kinesis-cc25", f"kinesis-cc25 trial 0, {WINDOW_S} s")
    return write_session(path, "lying", [trial]), len(samples)


class Attacker:
    """The predictor's token for ``cell`` from this process and, if ``forge``, one forged answer per
    frame (plus one far in the future), published on its own thread as a predictor would."""

    def __init__(self, endpoint: str, cell: str, forge: bool) -> None:
        self.node = Node("predictor", ServiceSettings(cell=cell, connect=[endpoint]))
        self.cell = cell
        self.frames: dict[int, TrackerFrame] = {}
        if forge:
            self.out = self.node.publisher(keys.PREDICTOR_HAND, cell)
            self.seq = 0
            self.node.subscribe(keys.TRACKER_FRAME, self._answer)
        self.node.announce()  # the liveliness token: "a predictor serves this cell"
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _forged(self, frame: TrackerFrame, frame_seq: int, stamp: float, mean: Vec3) -> None:
        t = frame.stamp
        self.out.put(
            HandPrediction(
                cell=self.cell, seq=self.seq, stamp=stamp, frame_seq=frame_seq,
                frame_wall=t, recv_wall=t, pub_wall=t, model="cgp", valid=True,
                mean=mean, variance=(1e-6, 1e-6, 1e-6), window_s=2.0, horizon_s=0.3, fit_ms=0.1,
            )
        )  # fmt: skip
        self.seq += 1

    def _answer(self, frame: TrackerFrame, _received: Received) -> None:
        k = frame.frame_seq
        self.frames[k] = frame
        if k < STAMP_PHASE:  # the right frame, a hand no one could have
            self._forged(frame, k, frame.stamp, FAR)
        elif k < SEQ_PHASE:  # the right frame_seq, another time (half a second later)
            self._forged(frame, k, frame.stamp + 0.5, frame.hand)
        else:  # this frame's answer, claimed for the next one
            self._forged(frame, k + 1, frame.stamp, frame.hand)
        self._forged(frame, k + 1000, frame.stamp, frame.hand)  # for a frame that will not come soon

    def _run(self) -> None:
        while not self._stop.is_set():
            self.node.poll(0.005)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.node.close()


def replay(procs: Stack, endpoint: str, cell: str, session: Path, frames: int, watch: Watcher) -> None:
    """The bridge replays ``session`` at 34 Hz into ``cell``; until a decision per frame is seen."""
    wait_until(lambda: "selector" in watch.alive(), 30, "the selector's token", interval=0.05)
    wait_until(lambda: "up (1 alive)" in procs.log("selector"), 10, "the selector to see the token")
    bridge = procs.start(
        "bridge", "tracker_bridge", "--connect", endpoint, "--cell", cell,
        "--sessions", str(session), "--pacing", "realtime", "--wait-for", "selector",
    )  # fmt: skip
    assert bridge.wait(40) == 0, procs.log("bridge")[-3000:]
    wait_until(lambda: len(watch.decisions) >= frames, 10, f"{frames} decisions")


def held_ms(decisions: list[TargetDecision]) -> np.ndarray:
    """How long the selector held each frame: its arrival to the decision's publication."""
    return np.array([(d.pub_wall - d.recv_wall) * 1e3 for d in decisions])


@pytest.mark.parametrize("deadline_ms", [20, 0])
def test_a_token_with_no_predictions_behind_it_does_not_stall_decisions(
    tmp_path: Path, endpoint: str, deadline_ms: int
) -> None:
    session, frames = short_session(tmp_path / "short.mcap")
    cell = unique_cell()
    with processes(tmp_path) as procs:
        procs.start("router", "router", "--listen", endpoint)
        procs.start(
            "selector", "selector", "--connect", endpoint, "--cell", cell, "--deadline-ms", str(deadline_ms)
        )
        attacker = Attacker(endpoint, cell, forge=False)
        watch = Watcher(endpoint, cell)
        try:
            replay(procs, endpoint, cell, session, frames, watch)
            status = watch.status("selector")
            config = procs.log("selector")
        finally:
            watch.close()
            attacker.close()
    # max_wait_ms's default, 5 s, without a deadline; but frames come in real time: no frame waits
    # once MAX_BEHIND newer ones wait behind it
    wait_ms = min(deadline_ms or 5000.0, MAX_BEHIND * FRAME_S * 1e3)
    assert f'"deadline_ms":{float(deadline_ms)}' in config and '"max_wait_ms":5000.0' in config
    decisions = sorted(watch.decision_msgs(), key=lambda d: d.frame_seq)
    assert [d.frame_seq for d in decisions] == list(range(frames)), "one decision per frame"
    held = held_ms(decisions)
    reasons = [(d.fallback_reason or "").split("; ")[0] for d in decisions]
    late = np.array([d.pub_wall - d.frame_wall for d in decisions]) * 1e3
    print(
        f"\ndeadline_ms={deadline_ms}: {frames} frames, {reasons.count('deadline')} waited out"
        f" ({wait_ms:.0f} ms each), {reasons.count('predictor_silent')} not waited for; held p50"
        f" {np.median(held):.2f} ms, p99 {np.percentile(held, 99):.1f} ms, max {held.max():.1f} ms;"
        f" frame to decision p50 {np.median(late):.2f} ms"
    )
    assert np.median(held) < 5, "frames wait for predictions that do not come"  # the review's 22.5 ms
    assert held.max() <= wait_ms + 100, "a frame waited beyond its bound"  # (+ tick and machine load)
    assert all(d.fallback and d.point == strategy_stc(Inputs(d.hand_used), SCENE).point for d in decisions)
    # two frames wait out their whole wait unanswered, then the token's predictor is silent
    first_free = reasons.index("predictor_silent")
    assert reasons[:first_free] == ["deadline"] * 2
    assert reasons[first_free:] == ["predictor_silent"] * (frames - first_free)
    tripped = decisions[first_free - 1].pub_wall  # the second wait ran out: the predictor is silent
    after = next(k for k, d in enumerate(decisions) if d.recv_wall > tripped)  # came after that
    steady = held[after:]
    pub = np.array([d.pub_wall for d in decisions[after:]])
    gaps = np.diff(pub)
    print(
        f"after the {after} frames that came before it was silent: held p50 {np.median(steady):.2f}"
        f" p99 {np.percentile(steady, 99):.2f} ms, {len(gaps) / (pub[-1] - pub[0]):.1f} decisions/s,"
        f" longest gap between decisions {gaps.max() * 1e3:.0f} ms"
    )
    assert np.percentile(steady, 99) < 10 and gaps.max() < 0.1
    assert len(gaps) / (pub[-1] - pub[0]) == pytest.approx(34, rel=0.1)
    assert status.deadline_misses == 2 and status.extra["silent_predictor_cells"] == 1
    assert status.extra["fallback_predictor_silent"] == frames - 2


def test_forged_predictions_are_refused_counted_and_never_steer(tmp_path: Path, endpoint: str) -> None:
    session, frames = short_session(tmp_path / "short.mcap")
    cell = unique_cell()
    with processes(tmp_path) as procs:
        procs.start("router", "router", "--listen", endpoint)
        # no real-time deadline: every forgery is paired with its frame however late this loaded
        # machine lets it come (the frame the seq forgery skips leaves MAX_BEHIND frames later)
        selector = ("--cell", cell, "--strategy", "STD", "--deadline-ms", "0")
        procs.start("selector", "selector", "--connect", endpoint, *selector)
        attacker = Attacker(endpoint, cell, forge=True)
        watch = Watcher(endpoint, cell)
        try:
            replay(procs, endpoint, cell, session, frames, watch)
            status = watch.status("selector")
            log = procs.log("selector")
        finally:
            watch.close()
            attacker.close()
    decisions = sorted(watch.decision_msgs(), key=lambda d: d.frame_seq)
    assert [d.frame_seq for d in decisions] == list(range(frames)), "one decision per frame"
    assert sorted(attacker.frames) == list(range(frames)), "the attacker answered every frame"
    expected = {k: "implausible_prediction" if k < STAMP_PHASE else "stale_prediction" for k in range(frames)}
    expected[SEQ_PHASE] = "deadline"  # its answer went to the next frame: it waited for its own
    steered = 0
    for d in decisions:
        hand = attacker.frames[d.frame_seq].hand
        without = strategy_stc(Inputs(hand), SCENE)  # STD's no-prediction counterpart
        assert d.fallback and d.fallback_reason is not None
        assert d.fallback_reason.split("; ") == [expected[d.frame_seq], "no prediction: as STC"], d
        assert (d.point, d.kind, d.rule, d.hand_used) == (without.point, without.kind, without.rule, hand)
        if d.frame_seq < STAMP_PHASE:
            steered += strategy_std(Inputs(hand, FAR), SCENE).point != without.point
    counts = {r: sum(v == r for v in expected.values()) for r in set(expected.values())}
    extra = status.extra
    print(
        f"\n{frames} frames, each answered by a forgery: refused {counts}; the far-away ones would have"
        f" changed {steered} of {STAMP_PHASE} decisions; status: implausible"
        f" {extra['fallback_implausible_prediction']}, stale {extra['fallback_stale_prediction']},"
        f" unpaired {extra['unpaired_predictions']}, late {extra['late_predictions']}, fallbacks"
        f" {status.fallbacks}"
    )
    assert steered >= 10, "the far-away forgery must be one that would have moved the robot"
    assert extra["fallback_implausible_prediction"] == counts["implausible_prediction"]
    assert extra["fallback_stale_prediction"] == counts["stale_prediction"]
    assert extra["unpaired_predictions"] == frames  # the far-future ones, all dropped on arrival
    assert status.fallbacks == frames and status.deadline_misses == 1
    assert "prediction refused on" in log and "implausible_prediction: predicted hand" in log

"""Tracker faults through the real processes: dropouts (frames missing 0.1–1 s), frozen positions
and 0.5 m jumps (as in the human_assembly data), replayed acked from sessions built here."""

from __future__ import annotations

import itertools
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from schemas import keys
from schemas.codec import decode
from schemas.messages import ExecutorEvent, HandPrediction, RobotState, TargetDecision, TrackerFrame
from schemas.scene import DEFAULT_SCENE, load_scene
from services.dataio.mcap_files import read_messages
from services.dataio.samples import TrackerSample
from services.dataio.sessions import SESSIONS_DIR, TrialRecord, load_session, write_session
from tests.conftest import processes, wait_until
from tests.faults.helpers import Watcher

pytestmark = pytest.mark.faults
STALE_S = 0.5
MIN_CLEARANCE_M = 0.05
DROPOUTS = ((2.0, 0.1), (3.0, 0.3), (5.6, 0.6), (8.0, 1.0))  # (start, length) s
FREEZES = ((5.4, 1.0), (9.0, 1.0))
JUMPS = ((2.5, 1), (5.8, 10), (9.0, 3))  # (start s, frames) of a 0.5 m jump toward the person
JUMP_M = 0.5


def faulty_session(path: Path) -> Path:
    """Trial 0 of the real session four times: clean, with dropouts, frozen, with jumps."""
    base = [f for f in load_session(SESSIONS_DIR / "real" / "kinesis-cc25.mcap").frames if f.trial == 0]
    scene = load_scene(DEFAULT_SCENE)
    person = np.array(scene.human.centre)

    def samples(fault: str) -> list[TrackerSample]:
        out = []
        for f in base:
            t, hand = f.stamp, np.array(f.hand)
            if fault == "dropout" and any(a <= t < a + n for a, n in DROPOUTS):
                continue
            if fault == "frozen":
                for a, n in FREEZES:
                    if a <= t < a + n:
                        hand = np.array(next(g.hand for g in base if g.stamp >= a))
            if fault == "jump":
                for a, n in JUMPS:
                    first = next(i for i, g in enumerate(base) if g.stamp >= a)
                    if first <= base.index(f) < first + n:
                        toward = (person - hand) / np.linalg.norm(person - hand)
                        hand = hand + JUMP_M * toward
            out.append(TrackerSample(t=t, hand=(float(hand[0]), float(hand[1]), float(hand[2]))))
        return out

    trials = [TrialRecord(samples(k), 2, 11, "faults", k) for k in ("clean", "dropout", "frozen", "jump")]
    return write_session(path, "faults", trials)


def total_var(p: HandPrediction) -> float:
    return float(sum(p.variance))


def test_dropouts_frozen_and_jumping_hands(tmp_path: Path, endpoint: str) -> None:
    session = faulty_session(tmp_path / "faults.mcap")
    recording = tmp_path / "run.mcap"
    with processes(tmp_path) as procs:
        procs.start_pipeline(endpoint, recording)
        bridge = procs.start(
            "bridge", "tracker_bridge", "--connect", endpoint, "--pacing", "acked", "--sessions", str(session)
        )
        assert bridge.wait(180) == 0, procs.log("bridge")[-3000:]
        watch = Watcher(endpoint)
        try:
            faults = watch.status("predictor").extra
            decided = watch.status("selector")
        finally:
            watch.close()
        print(f"\npredictor faults {faults}; selector fallbacks {decided.fallbacks}")
        assert faults == {"faults_gap": len(DROPOUTS), "faults_frozen": len(FREEZES), "faults_jump": 8}
        wait_until(lambda: procs.log("recorder").count(" trial ") >= 4, 30, "four trial summaries")
        for name in ("router", "predictor", "selector", "executor", "recorder"):
            assert procs.procs[name].poll() is None, f"{name} died:\n{procs.log(name)[-3000:]}"
        assert procs.stop("recorder") == 0
        assert "Traceback" not in "".join(procs.log(n) for n in ("predictor", "selector", "executor"))
        print("\n" + "\n".join(re.findall(r"\[cell0\].*", procs.log("recorder"))))

    by_topic: dict[str, list[Any]] = {}
    models: dict[Any, Any] = {
        keys.TRACKER_FRAME: TrackerFrame,
        keys.PREDICTOR_HAND: HandPrediction,
        keys.SELECTOR_TARGET: TargetDecision,
        keys.EXECUTOR_STATE: RobotState,
        keys.EXECUTOR_EVENT: ExecutorEvent,
    }
    topics = {stream.key("cell0"): (stream, model) for stream, model in models.items()}
    for m in read_messages(recording):
        if m.topic in topics:
            stream, model = topics[m.topic]
            by_topic.setdefault(stream.suffix, []).append(decode(m.payload, model))
    frames: list[TrackerFrame] = by_topic["tracker/frame"]
    hands = {p.frame_seq: p for p in by_topic["predictor/hand"]}
    states: list[RobotState] = sorted(by_topic["executor/state"], key=lambda s: s.frame_seq)
    events: list[ExecutorEvent] = by_topic["executor/event"]
    assert sorted(hands) == [f.seq for f in frames], "one prediction per frame"
    assert [s.frame_seq for s in states] == [f.seq for f in frames], "one state per frame"

    def trial_of(name: int) -> list[TrackerFrame]:
        return [f for f in frames if f.trial == name]

    clean = [hands[f.seq] for f in trial_of(0)][10:]
    typical = float(np.median([total_var(p) for p in clean]))

    # -- dropouts: the first prediction after a gap is less confident; the robot holds over long ones
    dropout = trial_of(1)
    gaps = [(a, b) for a, b in itertools.pairwise(dropout) if b.stamp - a.stamp > 0.05]
    assert len(gaps) == len(DROPOUTS)
    speeds = [
        (b.prop_path_m or 0) - (a.prop_path_m or 0)
        for a, b in itertools.pairwise(states)
        if 0 < b.stamp - a.stamp < 0.05
    ]
    step_max = max(speeds)  # the most the prop moves in one frame here
    for (a, b), (start, length) in zip(gaps, DROPOUTS, strict=True):
        after = hands[b.seq]
        ratio = total_var(after) / max(total_var(hands[a.seq]), 1e-12)
        sa = next(s for s in states if s.frame_seq == a.seq)
        sb = next(s for s in states if s.frame_seq == b.seq)
        moved = (sb.prop_path_m or 0) - (sa.prop_path_m or 0)
        holds = [e for e in events if e.event == "hold" and e.frame_seq == b.seq]
        print(
            f"dropout {length:.1f} s at {start:.1f} s: prediction after it valid={after.valid}, variance"
            f" x{ratio:.1f} of the frame before, prop moved {moved * 1e3:.0f} mm over the gap,"
            f" hold={bool(holds)}"
        )
        assert not after.valid and ratio > 10, "a gap must lower the predictor's confidence"
        gap = b.stamp - a.stamp
        if gap > STALE_S:
            assert holds, f"no hold over a {gap:.2f} s gap"
            assert holds[0].at_stamp is not None and abs(holds[0].at_stamp - (a.stamp + STALE_S)) < 0.02
            # motion only up to the stale timeout: at most what the prop does in that time
            assert moved <= step_max * (STALE_S / (1 / 34) + 1) + 1e-3
        else:
            assert not holds

    # -- frozen and jumping hands: the predictor says it is unsure, the robot keeps its clearance
    for trial, name in ((2, "frozen"), (3, "jump")):
        ps = [hands[f.seq] for f in trial_of(trial)][10:]
        worst = max(total_var(p) for p in ps)
        invalid = sum(not p.valid for p in ps)
        print(f"{name}: max variance {worst:.2e} m² (clean median {typical:.2e}), {invalid} invalid")
    frozen = trial_of(2)
    for start, length in FREEZES:
        held = [hands[f.seq] for f in frozen if start + 0.2 <= f.stamp - frozen[0].stamp < start + length]
        assert held and all(not p.valid and total_var(p) > 100 * typical for p in held), name
    jump = trial_of(3)
    jt0 = jump[0].stamp
    for start, n in JUMPS:
        i = next(i for i, f in enumerate(jump) if f.stamp - jt0 >= start)
        during = [hands[f.seq] for f in jump[i : i + n + 3]]
        before = hands[jump[i - 1].seq]
        peak = max(total_var(p) for p in during)
        print(
            f"jump of {n} frames at {start:.1f} s: variance x{peak / max(total_var(before), 1e-12):.0f},"
            f" {sum(not p.valid for p in during)} invalid"
        )
        assert peak > 100 * total_var(before) and all(not p.valid for p in during)
    closest = min(s.human_distance_m for s in states)
    print(f"closest the prop came to the person: {closest:.3f} m (clearance {MIN_CLEARANCE_M} m)")
    assert closest >= MIN_CLEARANCE_M
    decisions = sorted(by_topic["selector/target"], key=lambda d: d.frame_seq)
    for trial in (0, 1, 2, 3):
        seqs = {f.seq for f in trial_of(trial)}
        route = [d.point for d in decisions if d.frame_seq in seqs]
        route = [p for i, p in enumerate(route) if i == 0 or route[i - 1] != p]
        near = min((s for s in states if s.frame_seq in seqs), key=lambda s: s.human_distance_m)
        print(
            f"trial {trial}: targets {route}, closest {near.human_distance_m:.3f} m at {near.stamp:.2f} s"
            f" (segment {near.segment_from}->{near.segment_to})"
        )
    for trial in (1, 2, 3):
        # (each trial begins with the robot's way back from 11 to 2, the same in every trial: left out)
        seqs = {f.seq for f in trial_of(trial)}
        ts = [s for s in states if s.frame_seq in seqs]
        home = next(i for i, s in enumerate(ts) if s.target == 2 and not s.moving)
        print(f"trial {trial}: closest after reaching 2: {min(s.human_distance_m for s in ts[home:]):.3f} m")
    # a jumped hand never draws the robot to a new interaction point: it keeps its point or parks
    by_frame = {d.frame_seq: d for d in decisions}
    for start, n in JUMPS:
        i = next(i for i, f in enumerate(jump) if f.stamp - jt0 >= start)
        before_point = by_frame[jump[i - 1].seq].point
        for f in jump[i : i + n]:
            d = by_frame[f.seq]
            assert d.kind == "safe" or d.point == before_point, (start, d.point, d.kind, d.fallback_reason)

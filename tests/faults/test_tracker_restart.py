"""A tracker bridge killed mid-trial and started again replays from its first frame (seq 0, session
time 0, the same session and trial): the predictor and the executor follow the new clock at once
instead of refusing every frame as going back in time until the new stamps pass the old ones."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest

from services.stack import Stack
from tests.conftest import processes, wait_until
from tests.faults.helpers import Watcher
from tests.integration.test_pipeline import short_session

pytestmark = pytest.mark.faults


def start_bridge(procs: Stack, name: str, endpoint: str, session: Path) -> None:
    procs.start(
        name, "tracker_bridge", "--connect", endpoint, "--pacing", "realtime", "--sessions", str(session)
    )


def test_a_restarted_tracker_is_followed_at_once(tmp_path: Path, endpoint: str) -> None:
    session = short_session(tmp_path / "short.mcap")  # two 3 s trials
    with processes(tmp_path) as procs:
        procs.start_pipeline(endpoint, tmp_path / "run.mcap")
        watch = Watcher(endpoint)
        try:
            w = watch
            wait_until(lambda: {"predictor", "selector", "executor"} <= w.alive(), 90, "services up")
            start_bridge(procs, "bridge", endpoint, session)
            wait_until(lambda: len(w.states) >= 68, 30, "2 s of robot states")  # well into trial 0
            procs.procs["bridge"].send_signal(signal.SIGKILL)
            procs.procs["bridge"].wait(10)
            # the answers to the old run's last frames, still in flight at the kill, come in first
            wait_until(lambda: time.time() - w.states[-1].at > 0.3, 10, "the old run's states drained")
            killed = time.time()
            n_before = len(w.states)
            start_bridge(procs, "bridge2", endpoint, session)
            wait_until(lambda: w.token_up_after("tracker_bridge", killed) is not None, 30, "bridge back")
            wait_until(lambda: len(w.states) >= n_before + 68, 10, "2 s of states after the restart")
            predictor, executor = w.status("predictor"), w.status("executor")
        finally:
            watch.close()
        logs = procs.log("predictor") + procs.log("executor")
    after = [s for s in watch.states if s.at > killed]
    first = min(after, key=lambda s: s.at).message
    restarted_states = [s.message for s in after]
    print(
        f"\nafter the bridge's restart: first state for frame {first.frame_seq} (stamp {first.stamp:.2f} s),"  # type: ignore[attr-defined]
        f" {len(restarted_states)} states; predictor rejected {predictor.rejected},"
        f" executor rejected {executor.rejected}"
    )
    assert predictor.rejected == {} and executor.rejected == {}
    assert first.frame_seq <= 2, "the first frames of the new run are answered"  # type: ignore[attr-defined]
    assert logs.count("frames restarted") == 2
    # the predictor's window starts again: valid predictions once it has a few frames
    hands = [s.message for s in watch.hands if s.at > killed]
    assert all(h.valid for h in hands[10:]), [h.frame_seq for h in hands if not h.valid]  # type: ignore[attr-defined]
    assert any(e.message.event == "resume" and e.at > killed for e in watch.events)  # type: ignore[attr-defined]

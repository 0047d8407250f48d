"""Issue 13 item 6 through the real processes: sequence numbers that cannot be poisoned.

A predictor (one cell) and a recorder (``*``) take frames this process publishes at 34 Hz.
Mid-stream it forges what the review found: a valid frame with seq 2^64−1 (once from another
session, once claiming the real publisher's identity), a seq 0 with the real publisher's identity
(once taken as a restart at any time) and a seq 0 from a new publisher while the real one is live.
The predictor refuses the four (``seq_jump`` ×2, ``out_of_order`` ×2) and answers every real
frame, and the recorder counts the jumps per publisher. Then the publisher "restarts" (a new
publisher, counting from 0, once the old one is silent): the predictor takes it at once as a
restart, resets the cell's window and goes on answering.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import zenoh

from schemas import keys
from schemas.codec import encode
from schemas.messages import HandPrediction, TrackerFrame
from services.runtime import Node, ServiceSettings
from services.runtime.node import Publisher
from tests.conftest import processes, unique_cell, wait_until
from tests.faults.helpers import FRAME_S, Watcher

pytestmark = pytest.mark.faults
REAL = 100  # frames before the restart (3 s)
AFTER = 40  # frames of the restarted publisher


def frame(cell: str, seq: int) -> TrackerFrame:
    t = seq * FRAME_S
    return TrackerFrame(
        cell=cell, seq=seq, frame_seq=seq, stamp=t, session="seq", trial=0, hand=(0.3 + 0.1 * t, -0.2, 0.1)
    )


def test_forged_seqs_are_refused_and_a_restart_is_followed(tmp_path: Path, endpoint: str) -> None:
    cell = unique_cell()
    with processes(tmp_path) as procs:
        procs.start("router", "router", "--listen", endpoint)
        procs.start("predictor", "predictor", "--connect", endpoint, "--cell", cell, "--model", "cv")
        procs.start("recorder", "recorder", "--connect", endpoint, "--out-file", str(tmp_path / "seq.mcap"))
        watch = Watcher(endpoint, cell)
        tracker = Node("tracker_bridge", ServiceSettings(cell=cell, connect=[endpoint]))
        try:
            w = watch
            wait_until(lambda: {"predictor", "recorder"} <= w.alive(), 90, "services up")
            pub: Publisher[TrackerFrame] = tracker.publisher(keys.TRACKER_FRAME)
            session = tracker.session
            for seq in range(REAL):
                pub.put(frame(cell, seq))
                if seq == REAL // 2:
                    huge = encode(frame(cell, 2**64 - 1))
                    session.put(pub.key, huge)  # another session's
                    session.put(pub.key, huge, source_info=zenoh.SourceInfo(pub.id, 10**6))  # "the real one"
                    session.put(
                        pub.key, encode(frame(cell, 0)), source_info=zenoh.SourceInfo(pub.id, 10**6 + 1)
                    )
                    intruder = tracker.publisher(keys.TRACKER_FRAME)  # a new publisher, while pub is live
                    intruder.put(frame(cell, 0))
                    intruder.undeclare()
                time.sleep(FRAME_S)
            wait_until(lambda: len(w.hands) >= REAL, 20, "a prediction per real frame")
            before = w.status("predictor")
            pub.undeclare()  # the tracker "restarts": a new publisher, from 0, after a silence
            time.sleep(1.0)
            restarted: Publisher[TrackerFrame] = tracker.publisher(keys.TRACKER_FRAME)
            for seq in range(AFTER):
                restarted.put(frame(cell, seq))
                time.sleep(FRAME_S)
            wait_until(lambda: len(w.hands) >= REAL + AFTER, 20, "a prediction per frame after the restart")
            predictor, recorder = w.status("predictor"), w.status("recorder", cell)
        finally:
            tracker.close()
            watch.close()
        log = procs.log("predictor")
    hands: list[HandPrediction] = [s.message for s in watch.hands]  # type: ignore[misc]
    print(
        f"\npredictor rejected {predictor.rejected}; recorder seq counts "
        f"{ {k: v for k, v in recorder.extra.items() if str(k).startswith('seq')} }"
    )
    # the forged frames were refused, every real one answered once, in order
    assert before.rejected == {"seq_jump": 2, "out_of_order": 2}, before.rejected
    assert [h.frame_seq for h in hands[:REAL]] == list(range(REAL))
    assert log.count("frames restarted") == 1  # the restart only, none of the forgeries
    # the restart was followed at once: every frame of the new publisher answered, nothing refused
    assert [h.frame_seq for h in hands[REAL:]] == list(range(AFTER))
    assert predictor.rejected == before.rejected
    assert all(h.valid for h in hands[REAL + 5 :]), "a fresh window after the restart"
    # the recorder keeps everything, and counts the jumps per publisher
    assert recorder.extra["seq_jumps"] == 2 and recorder.extra["seq_back"] == 2, recorder.extra
    assert recorder.extra["seq_restarts"] == 1, recorder.extra
    frames_key = keys.TRACKER_FRAME.key(cell)
    named = {k: v for k, v in recorder.extra.items() if str(k).startswith(f"seq {frames_key} ")}
    assert len(named) == 3 and sum("jumps 1" in str(v) for v in named.values()) == 2, named

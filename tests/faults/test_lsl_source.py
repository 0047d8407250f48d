"""The bridge's LSL source fed by real liblsl outlets that misbehave: a stream of the wrong shape,
NaN and infinite samples, a clock that jumps, a bad marker, a stream that vanishes and comes back."""

from __future__ import annotations

import math
import os
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pylsl
import pytest

from schemas import keys
from schemas.codec import decode
from schemas.lsl import LABELS, MARKERS_TYPE, TrackerField
from schemas.messages import ServiceStatus, TrackerFrame
from services.runtime import open_session
from services.stack import Stack
from services.tracker_bridge.resample import STALL_S
from tests.conftest import processes, wait_until

pytestmark = pytest.mark.faults
HAND_LABELS = list(LABELS[TrackerField.HAND])


def outlet(name: str, labels: list[str], source_id: str, fmt: int = pylsl.cf_double64) -> pylsl.StreamOutlet:
    info = pylsl.StreamInfo(name, "MoCap", len(labels), 34.0, fmt, source_id)
    info.set_channel_labels(labels)
    return pylsl.StreamOutlet(info)


def status(endpoint: str, cell: str) -> ServiceStatus:
    with open_session("client", [endpoint]) as session:
        [reply] = list(session.get(keys.status_key(cell, "tracker_bridge"), timeout=5))
        assert reply.ok is not None
        return decode(reply.ok.payload.to_bytes(), ServiceStatus)


@pytest.fixture
def lsl_bridge(tmp_path: Path, endpoint: str) -> Iterator[tuple[Stack, str]]:
    name = f"hf-faults-{os.getpid()}-{uuid.uuid4().hex[:8]}"  # LSL is machine-wide: a name of our own
    with processes(tmp_path) as procs:
        procs.start("router", "router", "--listen", endpoint)
        procs.start(
            "bridge", "tracker_bridge", "--connect", endpoint, "--source", "lsl", "--wait-for", "[]",
            "--cell", "lsl1", "--lsl-streams", f'["name={name}"]', "--lsl-markers", f"name={name}-trials",
            "--lsl-resolve-s", "0.3",
        )  # fmt: skip
        yield procs, name


def test_lsl_streams_that_misbehave_are_refused_or_counted_and_the_bridge_goes_on(
    lsl_bridge: tuple[Stack, str], endpoint: str
) -> None:
    procs, name = lsl_bridge
    wrong = outlet(name, ["PosX", "PosY", "PosZ", "Conf"], f"{name}-wrong")  # labels that are no field
    wait_until(lambda: "refusing LSL stream" in procs.log("bridge"), 30, "the wrong stream refused")
    assert "none of its labels is a tracker field's" in procs.log("bridge")
    hand = outlet(name, HAND_LABELS, f"{name}-hand")
    info = pylsl.StreamInfo(
        f"{name}-trials", MARKERS_TYPE, 1, pylsl.IRREGULAR_RATE, pylsl.cf_string, f"{name}-m"
    )
    markers = pylsl.StreamOutlet(info)
    wait_until(lambda: "LSL streams resolved" in procs.log("bridge"), 30, "the right streams opened")
    del wrong
    with open_session("client", [endpoint]) as session:
        frames: list[TrackerFrame] = []
        session.declare_subscriber(
            keys.TRACKER_FRAME.key("lsl1"),
            lambda s: frames.append(decode(s.payload.to_bytes(), TrackerFrame)),
        )

        def push(n: int, hand_value: list[float] | None = None) -> None:
            for _ in range(n):
                hand.push_sample(hand_value or [0.1, 0.2, 0.3], pylsl.local_clock())
                time.sleep(1 / 34)

        assert hand.wait_for_consumers(10) and markers.wait_for_consumers(10)
        push(10)
        wait_until(lambda: len(frames) >= 5, 10, "frames from the stream")
        markers.push_sample(["the trial starts"], pylsl.local_clock())  # not a marker
        hand.push_sample([math.nan, 0.2, 0.3], pylsl.local_clock())  # tracking lost
        hand.push_sample([math.inf, 0.2, 0.3], pylsl.local_clock() + 0.001)
        time.sleep(1 / 34)
        hand.push_sample([0.1, 0.2, 0.3], pylsl.local_clock() + 30.0)  # a clock that jumps ahead
        push(1)
        hand.push_sample([0.1, 0.2, 0.3], pylsl.local_clock() - 5.0)  # ... and back
        push(5)
        del hand  # the tracker vanishes ...
        wait_until(lambda: "stalled" in procs.log("bridge"), 10, "the stall said")
        seen = len(frames)
        time.sleep(0.5)
        assert len(frames) == seen  # no frame made up meanwhile (the executor holds the robot)
        hand = outlet(name, HAND_LABELS, f"{name}-hand")  # ... and comes back with its source_id
        deadline = time.monotonic() + 20
        while len(frames) < seen + 5:
            assert time.monotonic() < deadline, procs.log("bridge")
            push(1, [0.4, 0.5, 0.6])
        assert frames[-1].hand == (0.4, 0.5, 0.6)
        stamps = [f.stamp for f in frames]
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    bridge = status(endpoint, "lsl1")
    assert bridge.rejected == {"undecodable": 1, "non_finite": 2, "time_jump": 1, "out_of_order": 1}, bridge
    extra = {k: int(v) for k, v in bridge.extra.items() if k.startswith("lsl_")}
    assert extra["lsl_streams_refused"] == 1 and extra["lsl_stalls"] >= 1 and extra["lsl_recoveries"] >= 1, (
        extra
    )
    assert procs.procs["bridge"].poll() is None  # alive through all of it


def test_a_lost_gaze_stream_does_not_stop_the_hand_and_a_hand_stream_of_another_shape_is_followed(
    tmp_path: Path, endpoint: str
) -> None:
    name = f"hf-faults-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    gaze_labels = list(LABELS[TrackerField.GAZE_DIRECTION])
    with processes(tmp_path) as procs:
        procs.start("router", "router", "--listen", endpoint)
        procs.start(
            "bridge", "tracker_bridge", "--connect", endpoint, "--source", "lsl", "--wait-for", "[]",
            "--cell", "lsl2", "--lsl-streams", f'["name={name}", "name={name}-gaze"]', "--lsl-markers", "",
        )  # fmt: skip
        hand = outlet(name, HAND_LABELS, f"{name}-a")
        gaze = outlet(f"{name}-gaze", gaze_labels, f"{name}-g")
        wait_until(lambda: "LSL streams resolved" in procs.log("bridge"), 30, "both streams opened")
        with open_session("client", [endpoint]) as session:
            frames: list[TrackerFrame] = []
            session.declare_subscriber(
                keys.TRACKER_FRAME.key("lsl2"),
                lambda s: frames.append(decode(s.payload.to_bytes(), TrackerFrame)),
            )
            assert hand.wait_for_consumers(10) and gaze.wait_for_consumers(10)

            def push(seconds: float, *outlets: tuple[pylsl.StreamOutlet, list[float]]) -> None:
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    t = pylsl.local_clock()
                    for o, value in outlets:
                        o.push_sample(value, t)
                    time.sleep(1 / 34)

            push(1.0, (hand, [0.1, 0.2, 0.3]), (gaze, [0.0, 0.0, 1.0]))
            wait_until(lambda: bool(frames) and frames[-1].gaze_direction == (0.0, 0.0, 1.0), 10, "gaze")
            del gaze  # the eye tracker goes: the hand's frames go on, without a gaze
            before = len(frames)
            push(STALL_S + 1.0, (hand, [0.1, 0.2, 0.3]))
            assert len(frames) - before >= 30 and frames[-1].gaze_direction is None, len(frames) - before
            # the hand tracker restarts as another stream, now with the gaze in it (another source_id)
            del hand
            both = outlet(name, HAND_LABELS + gaze_labels, f"{name}-b")
            deadline = time.monotonic() + 20
            while not (frames and frames[-1].hand == (0.7, 0.8, 0.9) and frames[-1].gaze_direction):
                assert time.monotonic() < deadline, procs.log("bridge")
                push(0.2, (both, [0.7, 0.8, 0.9, 0.0, 1.0, 0.0]))
            assert frames[-1].gaze_direction == (0.0, 1.0, 0.0)
        bridge = status(endpoint, "lsl2")
        extra = {k: int(v) for k, v in bridge.extra.items() if k.startswith("lsl_")}
        assert extra["lsl_reopened"] >= 1 and extra["lsl_stalls"] >= 2, extra
        assert procs.procs["bridge"].poll() is None, procs.log("bridge")

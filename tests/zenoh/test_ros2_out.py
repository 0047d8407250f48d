"""The ros2 adapter as its own process on loopback: a short replay's messages in on ``hri/<cell>/...``,
CDR out on ``hapticflow/<cell>/...`` (what zenoh-bridge-ros2dds routes to DDS), every payload
decoded by rosbags; a payload that does not decode is counted and the adapter goes on."""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from schemas import keys
from schemas.codec import decode, encode, encode_attachment, encoding_for
from schemas.messages import (
    ExecutorEvent,
    HandPrediction,
    RobotState,
    ServiceStatus,
    TargetDecision,
    TrackerFrame,
)
from schemas.ros2 import convert, topics
from schemas.scene import load_scene
from services.dataio.trajectories import load_segment_paths
from services.ros2.core import Ros2Out
from services.runtime import open_session
from services.stack import REPO
from tests.conftest import unique_cell, wait_until
from tests.ros2_replay import ROS_TYPES, Published, library_file, pipeline_messages, reference_typestore

pytestmark = pytest.mark.zenoh


@pytest.fixture
def router(endpoint: str) -> Iterator[str]:
    session = open_session("router", listen=[endpoint])
    yield endpoint
    session.close()


class Inbox:
    def __init__(self, session: zenoh.Session, key_expr: str) -> None:
        self.lock = threading.Lock()
        self.samples: list[tuple[str, bytes, str]] = []
        self.sub = session.declare_subscriber(key_expr, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.samples.append((str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding)))

    def count(self) -> int:
        with self.lock:
            return len(self.samples)


def arrived(inbox: Inbox, n: int) -> bool:
    return inbox.count() >= n


def status(session: zenoh.Session, cell: str) -> ServiceStatus:
    replies = [r.ok for r in session.get(keys.status_key(cell, "ros2"), timeout=5) if r.ok is not None]
    assert len(replies) == 1, replies
    return decode(replies[0].payload.to_bytes(), ServiceStatus)


def test_the_adapter_publishes_every_message_as_cdr_on_its_ros_keys(router: str, tmp_path: Path) -> None:
    cell = unique_cell()
    published = [
        Published(p.message.model_copy(update={"cell": cell}), p.key.replace("cell0", cell, 1), p.pub_wall)
        for p in pipeline_messages()
    ]
    n = Counter(type(p.message) for p in published)
    starts = sum(
        isinstance(p.message, ExecutorEvent) and p.message.event == "segment_start" for p in published
    )
    invalid = sum(isinstance(p.message, HandPrediction) and not p.message.valid for p in published)
    expected = {
        topics.JOINT_STATES: n[RobotState], topics.PROP_POSE: n[RobotState], topics.SEGMENTS: starts,
        topics.MARKERS: n[TrackerFrame] + n[HandPrediction] - invalid + n[TargetDecision],
        **{s.suffix: n[s.model] for s in keys.STREAMS},
    }  # fmt: skip
    mapping = convert.RosMapping(load_scene(), load_segment_paths(library_file()).joint_path)
    outputs = [len(Ros2Out(mapping).messages(p.message, 0)) for p in published]  # what each becomes
    assert sum(outputs) == sum(expected.values())
    log = open(tmp_path / "ros2.log", "wb")
    with open_session("client", [router]) as session:
        inbox = Inbox(session, f"{topics.ROOT}/{cell}/**")
        everything = Inbox(session, "**")  # all the router carries: the adapter puts nothing else
        adapter = subprocess.Popen(
            [sys.executable, "-m", "services.ros2", "--connect", router, "--cell", cell,
             "--library", str(library_file())],
            stdout=log, stderr=subprocess.STDOUT, cwd=REPO, env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
        log.close()
        try:
            token = keys.liveliness(cell, "ros2")
            wait_until(
                lambda: any(r.ok for r in session.liveliness().get(token, timeout=1)),
                30,
                f"the adapter's token ({(tmp_path / 'ros2.log').read_text()[-2000:]})",
                interval=0.1,
            )
            # in steps of 20 frames, each once the last step's ROS messages are in: the adapter's
            # puts are dropped under congestion (a slow ROS side never holds it back), and a burst
            # of thousands would congest the link to this test's own (Python) subscriber
            sent = 0
            for i, p in enumerate(published):
                encoding = zenoh.Encoding(encoding_for(type(p.message)))
                session.put(
                    p.key, encode(p.message), encoding=encoding, attachment=encode_attachment(p.pub_wall)
                )
                sent += outputs[i]
                if isinstance(p.message, TrackerFrame) and p.message.seq % 20 == 19:
                    wait_until(functools.partial(arrived, inbox, sent), 10, f"{sent} ROS messages")
            session.put(keys.EXECUTOR_STATE.key(cell), b"\xc1 garbage")
            total = sum(expected.values())
            wait_until(
                lambda: inbox.count() >= total, 30, f"{total} ROS messages ({inbox.count()})", interval=0.05
            )
            wait_until(
                lambda: status(session, cell).rejected.get("undecodable") == 1, 10, "the bad payload counted"
            )
            time.sleep(0.2)  # nothing more comes
            got = status(session, cell)
        finally:
            adapter.send_signal(signal.SIGTERM)
            try:
                code = adapter.wait(15)
            finally:
                adapter.kill()
    assert code == 0, (tmp_path / "ros2.log").read_text()[-3000:]
    by_name: dict[str, list[bytes]] = defaultdict(list)
    for key, payload, encoded in inbox.samples:
        assert encoded == "application/cdr"
        by_name[key.removeprefix(f"{topics.ROOT}/{cell}/")].append(payload)
    assert {name: len(v) for name, v in by_name.items()} == expected
    # what else the router carried: the test's own puts on hri/** (and only those), and the ROS keys
    others = [k for k, _, _ in everything.samples if not k.startswith(f"{topics.ROOT}/{cell}/")]
    assert all(k.startswith(f"hri/{cell}/") for k in others) and len(others) == len(published) + 1
    store = reference_typestore()
    decoded: dict[str, list[Any]] = {
        name: [store.deserialize_cdr(p, ROS_TYPES[name]) for p in v] for name, v in by_name.items()
    }
    states = [p.message for p in published if isinstance(p.message, RobotState)]
    assert [js.position.tolist() for js in decoded[topics.JOINT_STATES]] == [
        list(s.joints or ()) for s in states
    ]
    assert [js.name for js in decoded[topics.JOINT_STATES]] == [list(convert.UR_JOINT_NAMES)] * len(states)
    stamps = [js.header.stamp.sec * 10**9 + js.header.stamp.nanosec for js in decoded[topics.JOINT_STATES]]
    assert stamps == [round(p.pub_wall * 1e9) for p in published if isinstance(p.message, RobotState)]
    frames = [p.message for p in published if isinstance(p.message, TrackerFrame)]
    assert [(m.hand.x, m.hand.y, m.hand.z) for m in decoded["tracker/frame"]] == [f.hand for f in frames]
    assert all(len(t.points) > 10 for t in decoded[topics.SEGMENTS])
    assert got.messages_out[f"ros2/{topics.JOINT_STATES}"] == n[RobotState]
    assert got.messages_in["executor/state"] == n[RobotState] and got.rejected == {"undecodable": 1}
    assert got.extra["skipped_prediction_not_valid"] == invalid and int(got.extra["library_segments"]) > 400

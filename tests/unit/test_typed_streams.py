"""Streams carry their model's type: mypy, run on the code below, refuses each marked line (and
only those): a handler of another model, a put of another model, a built answer of another model."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from schemas import keys
from schemas.messages import STREAM_MODELS
from services.stack import REPO

pytestmark = pytest.mark.unit

# ``# E: code`` marks a line mypy must refuse with that error code; every other line must pass
CHECKED = """
from typing import assert_type

from schemas import keys
from schemas.codec import DecodeError, Rejection
from schemas.keys import Stream
from schemas.messages import (
    ExecutorEvent, HandPrediction, Message, RobotState, TrackerFrame, TrialInfo,
)
from services.runtime import Node, Received
from services.runtime.lineage import Lineage
from services.runtime.node import Publisher
from services.runtime.service import CellPublishers, answer_with


def on_frame(frame: TrackerFrame, received: Received) -> None: ...
def on_hand(hand: HandPrediction, received: Received) -> None: ...
def on_any(message: Message, received: Received) -> None: ...


def state(header: Lineage) -> RobotState:
    return RobotState(
        **header, executor="kinematic", tcp_position=(0, 0, 0), prop_position=(0, 0, 0),
        moving=False, human_distance_m=1.0,
    )


def wire(node: Node, frame: TrackerFrame, hand: HandPrediction, rx: Received) -> None:
    node.subscribe(keys.TRACKER_FRAME, on_frame)
    node.subscribe(keys.TRACKER_FRAME, on_any)  # a handler of any message takes frames too
    node.subscribe(keys.TRACKER_FRAME, on_hand)  # E: arg-type
    node.subscribe(keys.PREDICTOR_HAND, on_hand, cell="*", check_seq=False)
    pub = node.publisher(keys.TRACKER_FRAME)
    assert_type(pub, Publisher[TrackerFrame])
    pub.put(frame)
    pub.put(hand)  # E: arg-type
    assert_type(node.cell_publisher(keys.PREDICTOR_HAND, "c"), Publisher[HandPrediction])
    node.cell_publisher(keys.PREDICTOR_HAND, "c").put(frame)  # E: arg-type
    assert_type(CellPublishers(node, keys.TRACKER_TRIAL)["c"].stream, Stream[TrialInfo])
    assert_type(answer_with(node, keys.EXECUTOR_STATE, hand, rx, state), RobotState)
    answer_with(node, keys.EXECUTOR_EVENT, hand, rx, state)  # E: arg-type
    answer_with(node, keys.EXECUTOR_EVENT, hand, rx, lambda h: ExecutorEvent(**h, event="hold"))
    answer_with(node, keys.EXECUTOR_EVENT, hand, rx, lambda h: ExecutorEvent(**h, event="nap"))  # E: arg-type
    answer_with(node, keys.EXECUTOR_EVENT, hand, rx, lambda h: ExecutorEvent(**h, evnt="x"))  # E: call-arg
    answer_with(node, keys.TRACKER_FRAME, hand, rx, lambda h: frame)  # E: type-var
    for stream in keys.STREAMS:
        assert_type(stream, Stream[Message])
    node.reject("k", DecodeError(Rejection.UNKNOWN_POINT, "point 99"))
    node.reject("k", DecodeError(Rejection.UNKNOWN_PONT, "point 99"))  # E: attr-defined
"""

ERROR = re.compile(r"^(?P<file>[^:]+):(?P<line>\d+): error: .*\[(?P<code>[a-z-]+)\]$")


def test_streams_know_their_models() -> None:
    assert tuple(s.model for s in keys.STREAMS) == STREAM_MODELS
    assert keys.TRACKER_FRAME.model.__name__ == "TrackerFrame"


def test_mypy_refuses_a_message_of_another_stream(tmp_path: Path) -> None:
    source = tmp_path / "typed_streams_checked.py"
    source.write_text(CHECKED)
    expected = {
        (n, line.rsplit("# E: ", 1)[1].strip())
        for n, line in enumerate(CHECKED.splitlines(), start=1)
        if "# E: " in line
    }
    run = subprocess.run(
        [sys.executable, "-m", "mypy", "--config-file", str(REPO / "pyproject.toml"), str(source)],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    errors = [m for line in run.stdout.splitlines() if (m := ERROR.match(line))]
    found = {(int(m["line"]), m["code"]) for m in errors if Path(m["file"]).name == source.name}
    assert found == expected, run.stdout

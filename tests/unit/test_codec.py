"""Codec round trips for every model and a precise reason for each kind of bad input."""

from __future__ import annotations

import math
from typing import Any

import msgpack
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import BaseModel

from schemas.codec import DecodeError, decode, encode, encoding_for
from schemas.messages import (
    REPLY_MODELS,
    STREAM_MODELS,
    ExecutorEvent,
    HandPrediction,
    RobotState,
    ServiceConfig,
    ServiceStatus,
    StreamStats,
    TargetDecision,
    TrackerFrame,
    TrialInfo,
    TrialSummary,
)

pytestmark = pytest.mark.unit

HEADER: dict[str, Any] = dict(cell="cell0", seq=3, stamp=1.25, frame_seq=3)
WALLS: dict[str, Any] = dict(frame_wall=1000.0, recv_wall=1000.001, pub_wall=1000.002)
EXAMPLES = [
    TrackerFrame(
        **HEADER,
        session="s",
        trial=0,
        hand=(0.1, -0.2, 0.3),
        hand_velocity=(0.0, 0.1, 0.0),
        head_position=(-0.7, -0.7, 0.6),
        head_orientation=(0.0, 0.0, 0.0, 1.0),
        gaze_direction=(1.0, 0.0, 0.0),
    ),
    TrackerFrame(**HEADER, session="s", trial=1, hand=(0.1, -0.2, 0.3)),
    TrialInfo(**HEADER, phase="start", session="s", trial=0, from_point=2, to_point=11, participant="p01"),
    HandPrediction(
        **HEADER,
        **WALLS,
        model="cv",
        valid=True,
        mean=(0.1, 0.2, 0.3),
        variance=(1e-4, 1e-4, 1e-4),
        window_s=2.0,
        horizon_s=0.3,
        fit_ms=0.1,
        hyperparameters={"l": 0.5},
    ),
    TargetDecision(
        **HEADER, **WALLS, strategy="STA", point=11, kind="interaction", rule="nn", hand_used=(0.1, 0.2, 0.3)
    ),
    RobotState(
        **HEADER,
        **WALLS,
        executor="kinematic",
        tcp_position=(0.1, 0.2, 0.3),
        prop_position=(0.1, 0.2, 0.3),
        moving=True,
        segment_from=2,
        segment_to=11,
        target=11,
        human_distance_m=0.5,
        joints=(0.0,) * 6,
    ),
    ExecutorEvent(**HEADER, **WALLS, event="arrived", point_from=2, point_to=11),
    TrialSummary(
        **HEADER,
        session="s",
        trial=0,
        frames=10,
        frames_announced=10,
        streams={"tracker/frame": StreamStats(messages=10, first_seq=0, last_seq=9)},
        rejected={},
        duration_s=1.0,
    ),
    ServiceStatus(
        service="predictor", cell="cell0", uptime_s=1.0, messages_in={}, messages_out={}, rejected={}
    ),
    ServiceConfig(service="predictor", cell="cell0", settings={"model": "cv"}),
]


def test_every_model_has_an_example() -> None:
    assert {type(e) for e in EXAMPLES} == set(STREAM_MODELS) | set(REPLY_MODELS)


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(message: BaseModel) -> None:
    payload = encode(message)
    assert decode(payload, type(message)) == message
    assert encode(decode(payload, type(message))) == payload  # deterministic bytes


def test_encoding_names_schema_and_version() -> None:
    assert encoding_for(HandPrediction) == "application/msgpack;HandPrediction/1"


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@given(hand=st.tuples(finite, finite, finite), seq=st.integers(0, 2**62), stamp=finite)
def test_frame_round_trip_property(hand: tuple[float, float, float], seq: int, stamp: float) -> None:
    frame = TrackerFrame(cell="c", seq=seq, frame_seq=seq, stamp=stamp, session="s", trial=0, hand=hand)
    assert decode(encode(frame), TrackerFrame) == frame


def _reason(payload: bytes, model: type = TrackerFrame) -> DecodeError:
    with pytest.raises(DecodeError) as info:
        decode(payload, model)
    return info.value


def test_garbage_bytes_are_undecodable() -> None:
    err = _reason(b"garbage")
    assert err.reason == "undecodable" and "garbage" in str(err)


def test_truncated_payload_is_undecodable() -> None:
    assert _reason(encode(EXAMPLES[0])[:-5]).reason == "undecodable"


def test_msgpack_non_map_is_rejected() -> None:
    err = _reason(msgpack.packb([1, 2, 3]))
    assert err.reason == "not_a_map" and "list" in str(err)


def test_nan_is_named_with_its_field() -> None:
    fields = EXAMPLES[0].model_dump()
    fields["hand"] = [0.1, math.nan, 0.3]
    err = _reason(msgpack.packb(fields))
    assert err.reason == "non_finite" and "hand[1]" in str(err)


def test_infinity_is_non_finite() -> None:
    fields = EXAMPLES[0].model_dump()
    fields["stamp"] = math.inf
    assert _reason(msgpack.packb(fields)).reason == "non_finite"


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        (lambda f: f.pop("hand"), "hand"),
        (lambda f: f.update(extra_field=1), "extra_field"),
        (lambda f: f.update(seq=-1), "seq"),
        (lambda f: f.update(hand=[1.0, 2.0]), "hand"),
        (lambda f: f.update(cell="bad/cell"), "cell"),
        (lambda f: f.update(trial="first"), "trial"),
    ],
)
def test_schema_violations_name_the_field(change: object, needle: str) -> None:
    fields = EXAMPLES[0].model_dump()
    change(fields)  # type: ignore[operator]
    err = _reason(msgpack.packb(fields))
    assert err.reason == "schema" and needle in str(err)


def test_wrong_model_is_a_schema_error() -> None:
    assert _reason(encode(EXAMPLES[0]), HandPrediction).reason == "schema"


# -- hostile payloads are cheap to refuse -------------------------------------------------------


def _refused(payload: bytes, model: type[BaseModel] = TrackerFrame) -> tuple[DecodeError, float, int]:
    """The error, the seconds and the peak bytes Python allocated refusing ``payload``."""
    import time
    import tracemalloc

    tracemalloc.start()
    started = time.perf_counter()
    try:
        with pytest.raises(DecodeError) as caught:
            decode(payload, model)
        return caught.value, time.perf_counter() - started, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_a_million_key_map_is_refused_by_its_size_before_it_is_read() -> None:
    payload = msgpack.packb({str(k): k for k in range(1_000_000)})  # the review's 8.9 MB case, ~11 MB here
    err, seconds, peak = _refused(payload)
    assert err.reason == "too_large" and f"payload of {len(payload)} bytes" in str(err)
    assert seconds < 0.05 and peak < 1_000_000, (seconds, peak)


@pytest.mark.parametrize(
    ("payload", "names"),
    [
        (
            msgpack.packb({str(k): k for k in range(5000)}),
            "5000 exceeds max_map_len(256)",
        ),  # 40 KB: under the cap
        (
            msgpack.packb({"hyper": {str(k): 0.0 for k in range(300)}}),
            "300 exceeds max_map_len(256)",
        ),  # nested
        (b"\x91" * 60_000, "nested deeper"),  # 60 000 arrays one inside the next
    ],
)
def test_a_payload_under_the_cap_that_would_amplify_is_refused_as_too_large(
    payload: bytes, names: str
) -> None:
    err, seconds, peak = _refused(payload)
    assert err.reason == "too_large" and names in str(err), err
    assert seconds < 0.05 and peak < 5_000_000, (seconds, peak)


def test_each_model_states_its_cap_and_a_summary_may_be_large() -> None:
    for model in (*STREAM_MODELS, *REPLY_MODELS):
        assert getattr(model, "MAX_BYTES", 0) >= 64 * 1024, model
    frames = [{"t": k / 34, "point": 1 + k % 18, "kind": "interaction", "rule": "nn"} for k in range(20000)]
    assert len(msgpack.packb(frames)) > 64 * 1024  # a long live trial's timeline is over a frame's cap
    assert TrialSummary.MAX_BYTES > 10 * len(msgpack.packb(frames))  # 10 min of a decision per frame

"""Codec round trips for every model and a precise reason for each kind of bad input."""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar

import msgpack
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import BaseModel

from schemas.codec import (
    MAX_ATTACHMENT_BYTES,
    MAX_DETAIL,
    DecodeError,
    decode,
    decode_attachment,
    encode,
    encode_attachment,
    encoding_for,
    limits,
    preview,
)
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
    assert encoding_for(HandPrediction) == "application/msgpack;HandPrediction/2"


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


def test_each_model_states_its_cap_and_a_long_trials_summary_fits_its() -> None:
    for model in (*STREAM_MODELS, *REPLY_MODELS):
        assert getattr(model, "MAX_BYTES", 0) >= 64 * 1024, model
    n = 1000  # ~70 times the most measured (15 changes, 14 segments in a trial)
    timeline = [{"t": k / 34, "point": 1 + k % 18, "kind": "interaction", "rule": "gaze"} for k in range(n)]
    span = {"end_t": 1.0, "from_point": 20, "to_point": 11, "via": [21], "outcome": "preempted"}
    fields = EXAMPLES[7].model_dump(mode="json")
    fields["metrics"] = {
        "final_point": 1, "final_from": "metadata", "Td": None, "Tr": None, "Dr": 0.0, "SPd": 0, "SPr": 0,
        "Dh": None, "timeline": timeline, "segments": [{**span, "start_t": k / 34} for k in range(n)],
        "min_clearance_m": None, "fallbacks": {"deadline": 1, "no_predictor": 2},
    }  # fmt: skip
    summary = TrialSummary.model_validate(fields)
    assert 64 * 1024 < len(encode(summary)) <= TrialSummary.MAX_BYTES  # over a frame's cap, under its own
    assert decode(encode(summary), TrialSummary) == summary


def _costliest(model: type[BaseModel]) -> tuple[bytes, int]:
    """Tiny maps ({"a": 0}: 4 bytes, a ~200-byte dict each) nested in arrays as wide as the model
    allows, as many as its byte cap holds: what its caps let through that costs most to decode."""
    caps = limits(model)
    width, unit, maps = min(caps.max_array_len, 1024), b"\x81\xa1a\x00", 1
    while len(bigger := b"\xdc" + width.to_bytes(2, "big") + unit * width) <= caps.max_bytes - 64:
        unit, maps = bigger, maps * width
    count = min(width, (caps.max_bytes - 64) // len(unit))
    payload = b"\x81\xa4hand\xdc" + count.to_bytes(2, "big") + unit * count
    assert caps.max_bytes - len(payload) < len(unit) + 64  # it fills the cap
    return payload, count * maps


@pytest.mark.parametrize("model", [TrackerFrame, TrialSummary], ids=lambda m: m.__name__)
def test_the_costliest_payload_under_a_models_caps_is_cheap_to_refuse(model: type[BaseModel]) -> None:
    payload, maps = _costliest(model)
    times = []
    for _ in range(3):  # the least of three: what it costs, not what else the machine did meanwhile
        started = time.perf_counter()
        assert _reason(payload, model).reason in ("schema", "too_large")
        times.append(time.perf_counter() - started)
    _, _, peak = _refused(payload, model)
    cost = f"{min(times) * 1e3:.1f} ms, {peak / 1e6:.1f} MB"
    print(f"{model.__name__}: {maps} maps in {len(payload)} bytes, {cost}")
    assert min(times) < 0.05 and peak < 50_000_000, (times, peak)


def _frame_with(**fields: Any) -> bytes:
    return msgpack.packb({**EXAMPLES[0].model_dump(), **fields}, use_bin_type=True)


@pytest.mark.parametrize(
    ("payload", "names"),
    [
        (_frame_with(hand=[0] * 20_000), "20000 exceeds max_array_len(64)"),  # 20 KB → 160 KB of slots
        (_frame_with(session="s" * 5000), "5000 exceeds max_str_len(4096)"),
        (_frame_with(session=b"s" * 5000), "5000 exceeds max_bin_len(4096)"),
        (_frame_with(session=msgpack.ExtType(1, b"s" * 5000)), "5001 exceeds max_ext_len(4096)"),
        # headers that claim more than the payload holds, refused from the header
        (b"\xdd\xff\xff\xff\xff", "4294967295 exceeds max_array_len(64)"),
        (b"\xdf\xff\xff\xff\xff", "4294967295 exceeds max_map_len(256)"),
        (b"\x81\xa1a\xdd\x00\x00\x01\x00", "256 exceeds max_array_len(64)"),  # inside a map
    ],
)
def test_a_container_or_string_over_its_models_cap_is_too_large(payload: bytes, names: str) -> None:
    err, seconds, peak = _refused(payload)
    assert err.reason == "too_large" and names in str(err), err
    assert seconds < 0.05 and peak < 1_000_000, (seconds, peak)


@pytest.mark.parametrize("header", [b"\xdb\xff\xff\xff\xff", b"\xc6\xff\xff\xff\xff"], ids=["str32", "bin32"])
def test_a_string_claiming_4_gb_is_truncated_and_costs_nothing(header: bytes) -> None:
    err, seconds, peak = _refused(b"\x81\xa1a" + header + b"abc")
    assert err.reason == "undecodable" and seconds < 0.05 and peak < 100_000, (err, seconds, peak)


def test_the_caps_of_a_model_are_its_own() -> None:
    timeline = [{"t": 0.0, "point": 1, "kind": "interaction", "rule": "nn"}] * 1000
    fields = EXAMPLES[7].model_dump(mode="json")
    fields["metrics"] = {
        "final_point": 1, "final_from": "metadata", "Td": None, "Tr": None, "Dr": 0.0, "SPd": 0, "SPr": 0,
        "Dh": None, "timeline": timeline, "segments": [], "min_clearance_m": None, "fallbacks": {},
    }  # fmt: skip
    summary = decode(msgpack.packb(fields), TrialSummary)  # 1000 detections: a summary may
    assert summary.metrics is not None and len(summary.metrics.timeline) == 1000
    assert _reason(msgpack.packb({**HEADER, "hand": timeline})).reason == "too_large"  # a frame may not


class Roomy(ServiceConfig):
    """A model that lets 64 MB through the codec's caps, to test what pydantic's error costs."""

    MAX_BYTES: ClassVar[int] = 64 * 2**20
    MAX_STR_LEN: ClassVar[int] = 64 * 2**20


def test_an_over_long_string_is_named_by_its_path_with_a_preview_not_itself() -> None:
    payload = msgpack.packb({"service": "x" * 50_000_000, "cell": "c", "settings": {}})
    err, seconds, peak = _refused(payload, Roomy)
    assert err.reason == "schema" and "Roomy.service" in str(err) and "(50000000 characters)" in str(err)
    assert len(str(err)) < 300, str(err)
    # the decoded string (50 MB) and nothing as large again (its repr, to cut 80 characters of it)
    assert peak < 60_000_000 and seconds < 0.5, (peak, seconds)


def test_an_over_long_string_in_a_frame_is_a_schema_error_with_its_preview() -> None:
    err = _reason(_frame_with(session="é" * 1500))  # 3000 bytes: under the string cap, over the field's
    assert err.reason == "schema" and "TrackerFrame.session" in str(err), err
    assert "at most 128 characters" in str(err) and "(1500 characters)" in str(err) and len(str(err)) < 300


def test_a_map_key_in_an_error_path_is_cut() -> None:
    fields = EXAMPLES[3].model_dump()
    fields["hyperparameters"] = {"k" * 3000: "not a float"}
    err = _reason(msgpack.packb(fields), HandPrediction)
    assert err.reason == "schema" and "hyperparameters." in str(err) and len(str(err)) < 400, err


def test_previews_are_short_whatever_the_value() -> None:
    assert preview("x" * 10**7) == repr("x" * 80) + "… (10000000 characters)"
    assert preview(b"\x00" * 10**6).endswith("… (1000000 bytes)")
    assert preview(list(range(10**6))) == "list of 1000000 [0, 1, 2, 3, …]"
    assert preview({"a": "b" * 100}) == "dict of 1 {'a': " + repr("b" * 16) + "… (100 characters)}"
    big = "b" * 10**6
    assert len(preview(dict.fromkeys(map(str, range(10**5)), big))) < 300
    assert preview(1.5) == "1.5" and preview(None) == "None"


@pytest.mark.parametrize("depth", [100, 1000, 1023])
def test_a_field_nested_as_deep_as_msgpack_allows_is_a_schema_error(depth: int) -> None:
    payload = b"\x81\xa4hand" + b"\x91" * depth + b"\x00"  # {"hand": [[[…[0]…]]]}
    err, seconds, _ = _refused(payload)
    assert err.reason == "schema" and "list of 1 [list of 1 [" in str(err) and len(str(err)) < 1000, err
    assert seconds < 0.05, seconds


def test_an_error_detail_is_cut_to_its_cap() -> None:
    err = DecodeError("handler_error", "ValueError: " + "x" * 10**6)
    assert len(err.detail) == MAX_DETAIL and err.detail.endswith("…") and len(str(err)) < MAX_DETAIL + 20


def test_an_attachment_over_its_cap_is_not_unpacked() -> None:
    assert decode_attachment(encode_attachment(1000.5)) == 1000.5
    assert decode_attachment(msgpack.packb({"pub_wall": 1.0, "x": "y" * MAX_ATTACHMENT_BYTES})) is None

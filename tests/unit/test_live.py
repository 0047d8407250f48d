from __future__ import annotations

import json

import pytest

from services.tracker_bridge.live import BadSample, sample_from_datagram

pytestmark = pytest.mark.unit


def test_a_full_datagram_becomes_a_sample() -> None:
    s = sample_from_datagram(
        json.dumps(
            {"t": 1.5, "hand": [0.1, 0.2, 0.3], "gaze_direction": [1, 0, 0], "head_orientation": [0, 0, 0, 1]}
        ).encode()
    )
    assert s.t == 1.5 and s.hand == (0.1, 0.2, 0.3) and s.gaze_direction == (1.0, 0.0, 0.0)
    assert s.head_orientation == (0.0, 0.0, 0.0, 1.0) and s.hand_velocity is None


@pytest.mark.parametrize(
    ("data", "reason", "needle"),
    [
        (b"\xff\xfe", "undecodable", "not JSON"),
        (b"[1, 2]", "not_a_map", "list"),
        (b'{"t": 1}', "schema", "hand"),
        (b'{"t": 1, "hand": [1, 2]}', "schema", "hand must be 3"),
        (b'{"t": 1, "hand": [1, 2, "x"]}', "schema", "'x'"),
        (b'{"t": 1, "hand": [1, 2, NaN]}', "non_finite", "hand"),
        (b'{"t": 1, "hand": [1, 2, 3], "foo": 1}', "schema", "foo"),
    ],
)
def test_bad_datagrams_are_named(data: bytes, reason: str, needle: str) -> None:
    with pytest.raises(BadSample) as info:
        sample_from_datagram(data)
    assert info.value.reason == reason and needle in str(info.value)

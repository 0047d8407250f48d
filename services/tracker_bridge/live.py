"""A live source: a tracker (a Unity publisher, an OpenVR poller) sending one JSON datagram per sample.

Datagram: ``{"t": 12.345, "hand": [x, y, z], "hand_velocity": [...], "head_position": [...],
"head_orientation": [qx, qy, qz, qw], "gaze_direction": [...]}`` — only ``t`` (s, the
tracker's monotonic clock) and ``hand`` (m, robot base frame) are required. Anything else that
implements ``LiveSource`` (core.py) plugs into the bridge the same way.
"""

from __future__ import annotations

import json
import math
import socket
from collections.abc import Iterator
from typing import Any

from schemas.codec import Rejection
from services.dataio.samples import TrackerSample

OPTIONAL = {"hand_velocity": 3, "head_position": 3, "head_orientation": 4, "gaze_direction": 3}


class BadSample(ValueError):
    """A datagram that is not a sample; the bridge counts it and goes on."""

    def __init__(self, reason: Rejection, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def _vector(value: Any, size: int, name: str) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != size:
        raise BadSample(Rejection.SCHEMA, f"{name} must be {size} numbers, got {value!r}"[:120])
    out = []
    for v in value:
        if not isinstance(v, int | float) or isinstance(v, bool):
            raise BadSample(Rejection.SCHEMA, f"{name} holds {v!r}, not a number")
        if not math.isfinite(v):
            raise BadSample(Rejection.NON_FINITE, f"{name} = {value!r}")
        out.append(float(v))
    return tuple(out)


def sample_from_datagram(data: bytes) -> TrackerSample:
    try:
        obj = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise BadSample(Rejection.UNDECODABLE, f"not JSON: {data[:32]!r}") from None
    if not isinstance(obj, dict):
        raise BadSample(Rejection.NOT_A_MAP, f"JSON {type(obj).__name__}, expected an object")
    unknown = set(obj) - {"t", "hand", *OPTIONAL}
    if unknown:
        raise BadSample(Rejection.SCHEMA, f"unknown fields {sorted(unknown)}")
    if "t" not in obj or "hand" not in obj:
        raise BadSample(Rejection.SCHEMA, f"missing {sorted({'t', 'hand'} - set(obj))}")
    (t,) = _vector([obj["t"]], 1, "t")
    fields = {
        name: _vector(obj[name], size, name) for name, size in OPTIONAL.items() if obj.get(name) is not None
    }
    return TrackerSample(t=t, hand=_vector(obj["hand"], 3, "hand"), **fields)  # type: ignore[arg-type]


class UdpJsonSource:
    """Receives datagrams on ``host:port``; ``samples`` yields a ``TrackerSample`` or a ``BadSample`` each."""

    def __init__(self, listen: str, session_id: str = "live", poll_s: float = 0.05) -> None:
        host, _, port = listen.rpartition(":")
        self.session_id = session_id
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host or "127.0.0.1", int(port)))
        self._sock.settimeout(poll_s)
        self.address = self._sock.getsockname()

    def samples(self) -> Iterator[TrackerSample | BadSample | None]:
        """A sample, a bad one, or None when nothing arrived within the poll period."""
        while True:
            try:
                data = self._sock.recv(65536)
            except TimeoutError:
                yield None
                continue
            try:
                yield sample_from_datagram(data)
            except BadSample as bad:
                yield bad

    def close(self) -> None:
        self._sock.close()

"""A live tracker's datagram as a sample (pure: bytes in, a ``TrackerSample`` or a ``BadSample`` out).

Datagram: ``{"t": 12.345, "hand": [x, y, z], "hand_velocity": [...], "head_position": [...],
"head_orientation": [qx, qy, qz, qw], "gaze_direction": [...]}`` — only ``t`` (s, the
tracker's monotonic clock) and ``hand`` (m, robot base frame) are required. The socket side (who
may send, how big, how often) is ``udp.py``; the checks across samples (time, rate) are
``live_checks.py``. Anything else that implements ``LiveSource`` (core.py) plugs into the bridge.

Nothing a sender puts in a datagram stops the bridge: every failure of the parser (bad UTF-8, bad
JSON, an integer of thousands of digits, nesting deeper than the interpreter's stack, a constant
like ``NaN``) is a ``BadSample`` with its reason, counted by the bridge like any other.
"""

from __future__ import annotations

import json
import math
from typing import Any, Final, NoReturn

from schemas.codec import Rejection, clip
from services.dataio.samples import MAX_ABS_STAMP_S, TrackerSample  # |t|: a session's stamp bound

OPTIONAL = {"hand_velocity": 3, "head_position": 3, "head_orientation": 4, "gaze_direction": 3}
# |component| of each field. Positions: 100 m, beyond any room a tracker covers (a room-scale VR
# volume is ~10 m across); a hand's speed: 100 m/s, ten times a pitcher's release (~40 m/s);
# a quaternion's and a direction's: 10, room for an unnormalised one, none for 1e300.
LIMITS: Final = {"hand": 100.0, "head_position": 100.0, "hand_velocity": 100.0,
                 "head_orientation": 10.0, "gaze_direction": 10.0}  # fmt: skip
FIELDS: Final = frozenset({"t", "hand", *OPTIONAL})
# A full sample with every field at 17 significant digits is ~600 bytes; a datagram 4× that is not
# one sample, and is refused before it is parsed (udp.py reads at most this much of it).
MAX_DATAGRAM_BYTES: Final = 2048
# Digits of an integer literal: a coordinate in metres or a time in seconds needs a handful; the
# interpreter's own limit (4300, sys.int_info) would raise ValueError, and 10**400 overflows float().
MAX_INT_DIGITS: Final = 18
DETAIL_CHARS: Final = 120  # of a bad value quoted in a rejection's detail


class BadSample(ValueError):
    """A datagram that is not a sample; the bridge counts it and goes on."""

    def __init__(self, reason: Rejection, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason, self.detail = reason, detail


def _int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise BadSample(Rejection.TOO_LARGE, f"an integer of {len(text)} digits: {clip(text, 24)}")
    return int(text)


def _constant(name: str) -> NoReturn:  # NaN, Infinity, -Infinity: JSON has no such numbers
    raise BadSample(Rejection.NON_FINITE, f"the constant {name}")


def _parse(data: bytes) -> Any:
    if len(data) > MAX_DATAGRAM_BYTES:
        raise BadSample(Rejection.TOO_LARGE, f"{len(data)} bytes, at most {MAX_DATAGRAM_BYTES}")
    try:
        return json.loads(data, parse_int=_int, parse_constant=_constant)
    except BadSample:
        raise
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise BadSample(Rejection.UNDECODABLE, f"not JSON: {data[:32]!r}") from None
    except RecursionError:
        raise BadSample(
            Rejection.TOO_LARGE, f"nested deeper than the parser's stack: {data[:16]!r}"
        ) from None
    except Exception as exc:  # whatever else the parser raises is the datagram's fault, not ours
        raise BadSample(Rejection.UNDECODABLE, f"{type(exc).__name__}: {clip(str(exc), 80)}") from None


def checked_vector(value: Any, size: int, name: str) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != size:
        raise BadSample(Rejection.SCHEMA, clip(f"{name} must be {size} numbers, got {value!r}", DETAIL_CHARS))
    out = []
    for v in value:
        if not isinstance(v, int | float) or isinstance(v, bool):
            raise BadSample(Rejection.SCHEMA, clip(f"{name} holds {v!r}, not a number", DETAIL_CHARS))
        x = float(v)  # bounded: an int has at most MAX_INT_DIGITS digits
        if not math.isfinite(x):
            raise BadSample(Rejection.NON_FINITE, clip(f"{name} = {value!r}", DETAIL_CHARS))
        if name in LIMITS and abs(x) > LIMITS[name]:
            raise BadSample(
                Rejection.SCHEMA, clip(f"{name} = {value!r}: |{x:g}| > {LIMITS[name]:g}", DETAIL_CHARS)
            )
        out.append(x)
    return tuple(out)


def sample_from_datagram(data: bytes) -> TrackerSample:
    obj = _parse(data)
    if not isinstance(obj, dict):
        raise BadSample(Rejection.NOT_A_MAP, f"JSON {type(obj).__name__}, expected an object")
    unknown = set(obj) - FIELDS
    if unknown:
        raise BadSample(Rejection.SCHEMA, clip(f"unknown fields {sorted(unknown)}", DETAIL_CHARS))
    if "t" not in obj or "hand" not in obj:
        raise BadSample(Rejection.SCHEMA, f"missing {sorted({'t', 'hand'} - set(obj))}")
    (t,) = checked_vector([obj["t"]], 1, "t")
    if abs(t) > MAX_ABS_STAMP_S:
        raise BadSample(
            Rejection.SCHEMA, f"t = {t!r} s, beyond any monotonic clock (|t| ≤ {MAX_ABS_STAMP_S:g})"
        )
    fields = {
        name: checked_vector(obj[name], size, name)
        for name, size in OPTIONAL.items()
        if obj.get(name) is not None
    }
    return TrackerSample(t=t, hand=checked_vector(obj["hand"], 3, "hand"), **fields)  # type: ignore[arg-type]

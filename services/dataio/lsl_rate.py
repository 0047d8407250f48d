"""A session's 34 Hz frames as a tracker at another rate would send them (pure: frames in, samples
out), for ``hapticflow lsl-replay --rate``: a Vive at 90 Hz, an eye tracker at 120 Hz.

Within a run of frames (a trial's), samples fall on a grid of ``1 / rate_hz`` from the first
frame's stamp, the last frame's stamp closing it (a grid point within ``ON_GRID_S`` of it is it);
each field is linearly interpolated between the frames either side, a quaternion (the shorter
way) and the gaze ray normalised; a sample on a frame carries that frame's fields, one strictly
between two frames a field only both have.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

from schemas.lsl import TrackerField
from schemas.messages import TrackerFrame
from schemas.timing import FRAME_RATE_HZ, MAX_TRACKER_RATE_HZ, MIN_TRACKER_RATE_HZ

Values = dict[TrackerField, tuple[float, ...] | None]
UNIT_FIELDS: Final = (TrackerField.HEAD_ORIENTATION, TrackerField.GAZE_DIRECTION)
# A grid point this near a frame's stamp is on it (near the last frame's, it is that stamp): float
# rounding of k / rate (≤ 1e-9 s in an hour of session) is far below, a 1 kHz period far above.
ON_GRID_S: Final = 1e-6


@dataclass(frozen=True)
class RateSample:
    """One sample at ``t`` (the session's clock) and its fields' values."""

    t: float
    values: Values


def check_rate(rate_hz: float) -> float:
    """``rate_hz`` if it is a tracker's rate, else a ValueError naming it."""
    low, high = MIN_TRACKER_RATE_HZ, MAX_TRACKER_RATE_HZ
    if not low <= rate_hz <= high:  # NaN too
        raise ValueError(f"rate {rate_hz!r} Hz: a tracker's rate is {low:g}-{high:g} Hz")
    return rate_hz


def at_session_rate(rate_hz: float) -> bool:
    """Whether ``rate_hz`` is the sessions' own (each frame goes out as it was, not resampled)."""
    return abs(rate_hz - FRAME_RATE_HZ) < 1e-9


def frame_values(frame: TrackerFrame, fields: Sequence[TrackerField]) -> Values:
    """The frame's ``fields`` as tuples of floats (None where it has none)."""
    return {f: _tuple(getattr(frame, f.value)) for f in fields}


def resampled(
    run: Sequence[TrackerFrame], fields: Sequence[TrackerField], rate_hz: float
) -> list[RateSample]:
    """``run``'s frames as samples at ``rate_hz``; a ValueError names a stamp that does not increase."""
    period = 1.0 / check_rate(rate_hz)
    for a, b in itertools.pairwise(run):
        if not b.stamp > a.stamp:
            raise ValueError(f"frame seq {b.seq} at {b.stamp!r} s: not after seq {a.seq} at {a.stamp!r} s")
    if not run:
        return []
    first, last = run[0].stamp, run[-1].stamp
    times = [first + k * period for k in range(math.floor((last - first) / period) + 1)]
    if len(times) > 1 and last - times[-1] <= ON_GRID_S:
        times[-1] = last
    elif last - times[-1] > ON_GRID_S:
        times.append(last)
    out: list[RateSample] = []
    j = 0
    for t in times:
        while j + 1 < len(run) - 1 and run[j + 1].stamp <= t:
            j += 1
        a, b = run[j], run[min(j + 1, len(run) - 1)]
        on = a if abs(t - a.stamp) <= ON_GRID_S else b if abs(t - b.stamp) <= ON_GRID_S else None
        if on is not None:  # on a frame: its own fields, absent or not
            out.append(RateSample(t, frame_values(on, fields)))
            continue
        w = (t - a.stamp) / (b.stamp - a.stamp)
        values = {f: _between(f, _tuple(getattr(a, f.value)), _tuple(getattr(b, f.value)), w) for f in fields}
        out.append(RateSample(t, values))
    return out


def _tuple(value: Sequence[float] | None) -> tuple[float, ...] | None:
    return None if value is None else tuple(float(x) for x in value)


def _between(
    field: TrackerField, a: tuple[float, ...] | None, b: tuple[float, ...] | None, w: float
) -> tuple[float, ...] | None:
    if a is None or b is None:
        return None
    if field is TrackerField.HEAD_ORIENTATION and sum(x * y for x, y in zip(a, b, strict=True)) < 0:
        b = tuple(-x for x in b)  # q and −q are one rotation: the shorter way between them
    mixed = tuple(x + w * (y - x) for x, y in zip(a, b, strict=True))
    if field in UNIT_FIELDS:
        norm = math.sqrt(sum(x * x for x in mixed))
        return mixed if norm == 0.0 else tuple(x / norm for x in mixed)
    return mixed

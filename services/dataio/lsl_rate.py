"""A session's 34 Hz frames as a tracker at another rate would send them (pure: frames in, samples
out), for ``hapticflow lsl-replay --rate``: a Vive at 90 Hz, an eye tracker at 120 Hz.

Within a run of frames (a trial's), samples fall on a grid of ``1 / rate_hz`` from the first
frame's stamp, the last frame's stamp closing it; each field is linearly interpolated between the
frames either side, a quaternion (the shorter way) and the gaze ray normalised; a field absent
from either frame is absent from the sample. At 34 Hz each frame is its own sample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

from schemas.lsl import TrackerField
from schemas.messages import TrackerFrame

Values = dict[TrackerField, tuple[float, ...] | None]
UNIT_FIELDS: Final = (TrackerField.HEAD_ORIENTATION, TrackerField.GAZE_DIRECTION)
ON_GRID_S: Final = 1e-9  # the last frame's stamp this close to a grid point is that point


@dataclass(frozen=True)
class RateSample:
    """One sample at ``t`` (the session's clock) and its fields' values."""

    t: float
    values: Values


def frame_values(frame: TrackerFrame, fields: Sequence[TrackerField]) -> Values:
    return {f: _tuple(getattr(frame, f.value)) for f in fields}


def resampled(
    run: Sequence[TrackerFrame], fields: Sequence[TrackerField], rate_hz: float
) -> list[RateSample]:
    """``run``'s frames (stamps increasing) as samples at ``rate_hz``."""
    if not run:
        return []
    first, last = run[0].stamp, run[-1].stamp
    period = 1.0 / rate_hz
    times = [first + k * period for k in range(math.floor((last - first) / period + ON_GRID_S / period) + 1)]
    if last - times[-1] > ON_GRID_S:
        times.append(last)
    out: list[RateSample] = []
    j = 0
    for t in times:
        while j + 1 < len(run) - 1 and run[j + 1].stamp <= t:
            j += 1
        a, b = run[j], run[min(j + 1, len(run) - 1)]
        w = 0.0 if b.stamp <= a.stamp else min(max((t - a.stamp) / (b.stamp - a.stamp), 0.0), 1.0)
        out.append(
            RateSample(
                t,
                {f: _between(f, _tuple(getattr(a, f.value)), _tuple(getattr(b, f.value)), w) for f in fields},
            )
        )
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

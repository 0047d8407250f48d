"""``lsl-replay --rate``: a session's 34 Hz frames as a tracker at another rate sends them."""

from __future__ import annotations

import itertools
import math

import pytest

from schemas.lsl import TrackerField
from schemas.messages import TrackerFrame, TrialInfo
from schemas.timing import FRAME_PERIOD_S
from services.dataio.lsl_rate import RateSample, resampled
from services.dataio.lsl_replay import schedule

pytestmark = pytest.mark.unit
HAND, HEAD_Q, GAZE = TrackerField.HAND, TrackerField.HEAD_ORIENTATION, TrackerField.GAZE_DIRECTION


def frame(seq: int, t: float, **fields: object) -> TrackerFrame:
    hand = (0.1 * seq, 0.0, 1.0)
    return TrackerFrame(cell="c", seq=seq, frame_seq=seq, session="s", trial=0, stamp=t, hand=hand, **fields)  # type: ignore[arg-type]


def test_samples_fall_on_the_rate_grid_closed_by_the_last_frame_and_are_interpolated() -> None:
    run = [frame(k, 2.0 + k * FRAME_PERIOD_S) for k in range(35)]  # 1 s of frames
    out = resampled(run, [HAND], 90.0)
    times = [s.t for s in out]
    assert times[0] == run[0].stamp and times[-1] == run[-1].stamp
    assert len(out) == 91  # 0, 1/90, ..., 1 s
    assert all(abs(b - a - 1 / 90) < 1e-9 for a, b in itertools.pairwise(times))
    for s in out:  # the hand moves 0.1 m a frame: linear between the frames either side
        hand = s.values[HAND]
        assert hand is not None and hand[0] == pytest.approx(0.1 * (s.t - 2.0) / FRAME_PERIOD_S, abs=1e-9)


def test_a_grid_that_misses_the_last_frame_ends_on_it() -> None:
    run = [frame(k, k * FRAME_PERIOD_S) for k in range(4)]
    out = resampled(run, [HAND], 90.0)
    assert out[-1].t == run[-1].stamp and out[-2].t < run[-1].stamp
    assert out[-1].values[HAND] == pytest.approx((0.3, 0.0, 1.0))


def test_a_quaternion_takes_the_shorter_way_and_unit_fields_stay_unit() -> None:
    half = math.sqrt(0.5)
    a = frame(0, 0.0, head_orientation=(0.0, 0.0, 0.0, 1.0), gaze_direction=(1.0, 0.0, 0.0))
    # −(0, 0, sin 45°, cos 45°): the same 90° turn about z, its sign flipped (the long way round)
    b = frame(1, FRAME_PERIOD_S, head_orientation=(0.0, 0.0, -half, -half), gaze_direction=(0.0, 1.0, 0.0))
    (mid,) = [s for s in resampled([a, b], [HEAD_Q, GAZE], 2 / FRAME_PERIOD_S) if 0 < s.t < b.stamp]
    q, g = mid.values[HEAD_Q], mid.values[GAZE]
    assert q is not None and g is not None
    assert math.hypot(*q) == pytest.approx(1.0) and math.hypot(*g) == pytest.approx(1.0)
    assert q[3] > 0.9 and q[2] > 0  # halfway, 45° about z: (0, 0, sin 22.5°, cos 22.5°)
    assert q == pytest.approx((0.0, 0.0, math.sin(math.pi / 8), math.cos(math.pi / 8)))
    assert g == pytest.approx((half, half, 0.0))


def test_a_field_absent_from_either_frame_is_absent_between_them_and_a_frame_keeps_its_own() -> None:
    a = frame(0, 0.0, gaze_direction=(1.0, 0.0, 0.0))
    b = frame(1, FRAME_PERIOD_S)
    c = frame(2, 2 * FRAME_PERIOD_S, gaze_direction=(0.0, 1.0, 0.0))
    out = resampled([a, b, c], [HAND, GAZE], 68.0)  # on a, between, on b, between, on c
    assert [s.t for s in out] == pytest.approx([k * FRAME_PERIOD_S / 2 for k in range(5)])
    assert [s.values[GAZE] for s in out] == [(1.0, 0.0, 0.0), None, None, None, (0.0, 1.0, 0.0)]
    assert all(s.values[HAND] is not None for s in out)


def test_one_frame_is_one_sample_and_a_grid_just_short_of_the_last_frame_ends_on_it() -> None:
    (only,) = resampled([frame(0, 5.0)], [HAND], 90.0)
    assert only.t == 5.0 and only.values[HAND] == (0.0, 0.0, 1.0)
    last = 3 / 90 - 5e-10  # the third grid point rounds past it: it is the last frame's stamp
    out = resampled([frame(0, 0.0), frame(1, last)], [HAND], 90.0)
    assert [s.t for s in out][-1] == last and len(out) == 4
    out = resampled([frame(0, 0.0), frame(1, 3 / 90 + 2e-9)], [HAND], 90.0)
    assert len(out) == 4 and out[-1].t == 3 / 90 + 2e-9  # no second sample 2 ns after the grid's


def test_stamps_that_do_not_increase_and_rates_no_tracker_has_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match=r"frame seq 1 at 0\.0 s: not after seq 0 at 0\.5 s"):
        resampled([frame(0, 0.5), frame(1, 0.0)], [HAND], 90.0)
    for rate in (0.0, -90.0, math.nan, 5000.0):
        with pytest.raises(ValueError, match="a tracker's rate is 1-1000 Hz"):
            resampled([frame(0, 0.0)], [HAND], rate)


def test_the_schedule_at_34_hz_is_every_frame_as_it_was_and_markers_name_the_next_frame() -> None:
    start = TrialInfo(cell="c", seq=0, frame_seq=0, session="s", trial=0, phase="start", stamp=0.0)
    end = start.model_copy(update={"phase": "end", "stamp": 2 * FRAME_PERIOD_S})
    frames = [frame(k, k * FRAME_PERIOD_S) for k in range(3)]
    items = list(schedule([start, *frames, end], [HAND], 34.0))
    assert items[0] == (start, frames[0].stamp) and items[-1] == (end, None)
    samples = [i for i in items if isinstance(i, RateSample)]
    assert [s.t for s in samples] == [f.stamp for f in frames]
    assert [s.values[HAND] for s in samples] == [f.hand for f in frames]
    at_90 = [i for i in schedule([start, *frames, end], [HAND], 90.0) if isinstance(i, RateSample)]
    assert (
        len(at_90) == 7 and at_90[-1].t == frames[-1].stamp
    )  # 2 periods at 90 Hz: 0 … 5.3/90 s, then the last

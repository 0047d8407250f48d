"""The LSL source's pure parts: selectors, layouts checked against a stream's metadata, markers,
the resampling onto 34 Hz frames, and a live source's trials."""

from __future__ import annotations

import math

import pytest

from schemas.codec import DecodeError, Rejection
from schemas.lsl import LABELS, TrackerField, TrialMarker, marker_text, parse_marker
from schemas.messages import TrialInfo
from schemas.timing import FRAME_PERIOD_S
from services.dataio.samples import TrackerSample
from services.runtime.refusal import StartRefused
from services.tracker_bridge.core import TrialMark
from services.tracker_bridge.flow import LiveTrials
from services.tracker_bridge.lsl_layout import (
    StreamDescription,
    StreamRefused,
    StreamSelector,
    check_layouts,
    layout_of,
    selectors,
)
from services.tracker_bridge.resample import MAX_WAIT_S, STALL_S, Resampler, StreamSpec

pytestmark = pytest.mark.unit
P = FRAME_PERIOD_S
HAND = TrackerField.HAND
GAZE = TrackerField.GAZE_DIRECTION
S_HAND = StreamSpec((HAND,), P)  # a hand stream at the contract's rate
S_GAZE = StreamSpec((GAZE,), P)


def desc(
    labels: list[str | None] | None, count: int | None = None, fmt: str = "float32"
) -> StreamDescription:
    n = count if count is not None else len(labels or [])
    return StreamDescription("hand", "MoCap", "src", n, fmt, 90.0, tuple(labels) if labels else None)


# -- selectors and layouts ---------------------------------------------------------------------
def test_selectors_name_a_property_or_default_to_the_name_and_refuse_anything_else() -> None:
    assert StreamSelector.parse("HandPose") == StreamSelector("name", "HandPose")
    assert StreamSelector.parse("type=Gaze") == StreamSelector("type", "Gaze")
    assert StreamSelector.parse("source_id=x;channels=hand_x,,hand_z").channels == ("hand_x", "", "hand_z")
    for bad in ("color=red", "name=", "name=x;labels=a", "name=x;channels=hand_q"):
        with pytest.raises(StartRefused):
            StreamSelector.parse(bad)
    with pytest.raises(StartRefused, match="names no stream"):
        selectors([], "")
    assert selectors(["a"], " ")[1] is None


def test_a_layout_reads_the_streams_own_labels_in_any_order_and_skips_channels_it_does_not_know() -> None:
    labels = ["gaze_z", "hand_y", "button", "hand_x", "gaze_x", "hand_z", "gaze_y"]
    layout = layout_of(desc(labels), StreamSelector("name", "hand"))  # type: ignore[arg-type]
    assert dict(layout.fields) == {HAND: (3, 1, 5), GAZE: (4, 6, 0)}
    values = layout.values([3.0, 2.0, 9.0, 1.0, 0.1, 3.5, 0.2])
    assert values == {HAND: (1.0, 2.0, 3.5), GAZE: (0.1, 0.2, 3.0)}
    # a NaN among a field's channels: that field absent from the sample, the rest kept
    values = layout.values([math.nan, 2.0, 9.0, 1.0, 0.1, 3.5, 0.2])
    assert values == {HAND: (1.0, 2.0, 3.5), GAZE: None}


@pytest.mark.parametrize(
    ("stream", "selector", "reason"),
    [
        (desc(["hand_x", "hand_y", "hand_z"], fmt="string"), "name=hand", "channel format string"),
        (desc(None, count=3), "name=hand", "carry no labels"),
        (desc(["hand_x", "hand_y", "hand_z"], count=4), "name=hand", "4 channels but 3 labels"),
        (desc(["hand_x", "hand_y"]), "name=hand", r"lacks the channels \['hand_z'\]"),
        (desc(["hand_x", "hand_x", "hand_z"]), "name=hand", "twice"),
        (desc(["PosX", "PosY", "PosZ"]), "name=hand", "none of its labels"),
        (desc(None, count=7), "name=hand;channels=hand_x,hand_y,hand_z", "7 channels but 3 labels"),
    ],
)
def test_a_stream_that_does_not_fit_is_refused_with_why(
    stream: StreamDescription, selector: str, reason: str
) -> None:
    with pytest.raises(StreamRefused, match=reason):
        layout_of(stream, StreamSelector.parse(selector))


def test_a_selector_maps_the_channels_of_a_stream_with_other_labels() -> None:
    stream = desc(["PosX", "PosY", "PosZ", "Conf"])
    layout = layout_of(stream, StreamSelector.parse("name=hand;channels=hand_x,hand_y,hand_z,"))
    assert dict(layout.fields) == {HAND: (0, 1, 2)}


def test_layouts_together_carry_the_hand_once_and_no_field_twice() -> None:
    hand = layout_of(desc(list(LABELS[HAND])), StreamSelector("name", "a"))
    gaze = layout_of(desc(list(LABELS[GAZE])), StreamSelector("name", "b"))
    check_layouts([hand, gaze])
    with pytest.raises(StreamRefused, match="no stream carries the hand"):
        check_layouts([gaze])
    with pytest.raises(StreamRefused, match="comes from both"):
        check_layouts([hand, hand])


# -- markers ------------------------------------------------------------------------------------
def test_markers_round_trip_and_bad_ones_name_what_is_wrong() -> None:
    marker = TrialMarker(phase="start", trial=3, from_point=2, to_point=11)
    assert parse_marker(marker_text(marker)) == marker
    for text, reason, detail in (
        ("trial 3 starts", Rejection.UNDECODABLE, "not JSON"),
        ("[1, 2]", Rejection.NOT_A_MAP, "list"),
        ('{"phase": "middle", "trial": 1}', Rejection.SCHEMA, "phase"),
        ('{"phase": "start", "trial": -1}', Rejection.SCHEMA, "trial"),
        ('{"phase": "start", "trial": 1, "colour": 2}', Rejection.SCHEMA, "colour"),
        ("x" * 2000, Rejection.TOO_LARGE, "2000 characters"),
    ):
        with pytest.raises(DecodeError) as err:
            parse_marker(text)
        assert err.value.reason is reason and detail in err.value.detail, err.value


# -- resampling ---------------------------------------------------------------------------------
def hand_at(t: float) -> tuple[float, float, float]:
    return (t, 2 * t, -t)


def test_a_34_hz_hand_stream_passes_through_sample_for_sample_with_the_gaze_taken_at_its_times() -> None:
    r = Resampler({"hand": S_HAND, "gaze": S_GAZE}, "hand", 0.0, pass_through=True)
    times = [0.0, 0.0291, 0.0593, 0.0880]  # a tracker's own, uneven spacing
    out = []
    for t in times:
        r.add("hand", t, {HAND: hand_at(t)}, now=t)
        assert r.due(now=t) == []  # waits for the gaze stream ...
        r.add("gaze", t, {GAZE: (0.0, 0.0, t)}, now=t)
        out += r.due(now=t)  # ... and goes once it is there
    assert [s.t for s in out if isinstance(s, TrackerSample)] == times
    assert [s.hand for s in out if isinstance(s, TrackerSample)] == [hand_at(t) for t in times]
    assert [s.gaze_direction for s in out if isinstance(s, TrackerSample)] == [(0.0, 0.0, t) for t in times]


def test_a_90_hz_stream_is_resampled_onto_the_34_hz_grid_by_interpolation() -> None:
    r = Resampler({"hand": S_HAND}, "hand", 0.0)
    out: list[object] = []
    t = 0.0
    while t < 1.0:
        r.add("hand", t, {HAND: hand_at(t)}, now=t)
        out += r.due(now=t)
        t += 1 / 90
    samples = [s for s in out if isinstance(s, TrackerSample)]
    assert len(samples) == int(1.0 / P) + 1 - (samples[-1].t + P < 1.0 - 1 / 90)
    for k, s in enumerate(samples):
        assert s.t == pytest.approx(k * P, abs=1e-12)
        assert s.hand == pytest.approx(hand_at(s.t), abs=1e-9)  # linear motion: interpolation is exact


def test_a_stream_behind_the_hand_is_waited_for_then_held_for_one_frame_then_absent() -> None:
    r = Resampler({"hand": S_HAND, "gaze": S_GAZE}, "hand", 0.0, pass_through=True)
    r.add("gaze", 0.0, {GAZE: (1.0, 0.0, 0.0)}, now=0.0)
    r.add("hand", 0.0, {HAND: hand_at(0.0)}, now=0.0)
    assert len(r.due(now=0.0)) == 1
    r.add("hand", P, {HAND: hand_at(P)}, now=P)
    assert r.due(now=P) == []  # the gaze may still come
    [held] = r.due(now=P + MAX_WAIT_S + 1e-9)
    assert isinstance(held, TrackerSample) and held.gaze_direction == (1.0, 0.0, 0.0)
    r.add("hand", 3 * P, {HAND: hand_at(3 * P)}, now=3 * P)
    assert r.due(now=3 * P) == []
    [late] = r.due(now=3 * P + MAX_WAIT_S + 1e-9)
    assert isinstance(late, TrackerSample) and late.gaze_direction is None and r.stats.held_values == 1


def test_a_gaze_lost_between_samples_is_not_interpolated_across() -> None:
    r = Resampler({"hand": S_HAND, "gaze": S_GAZE}, "hand", 0.0)
    r.add("gaze", 0.0, {GAZE: (1.0, 0.0, 0.0)}, now=0.0)
    r.add("hand", 0.0, {HAND: hand_at(0.0)}, now=0.0)
    r.due(now=0.0)
    r.add("gaze", 0.02, {GAZE: None}, now=0.02)  # a blink
    r.add("gaze", 0.04, {GAZE: (0.0, 1.0, 0.0)}, now=0.04)
    r.add("hand", 0.04, {HAND: hand_at(0.04)}, now=0.04)
    [frame] = r.due(now=0.04)
    assert isinstance(frame, TrackerSample) and frame.t == pytest.approx(P) and frame.gaze_direction is None


def test_a_stalled_hand_stream_stops_the_frames_and_restarts_the_grid_at_its_next_sample() -> None:
    r = Resampler({"hand": S_HAND}, "hand", 0.0)
    r.add("hand", 0.0, {HAND: hand_at(0.0)}, now=0.0)
    assert len(r.due(now=0.0)) == 1
    assert r.stalled(now=STALL_S / 2) == [] and r.stalled(now=STALL_S + 0.01) == ["hand"]
    assert r.stalled(now=STALL_S + 0.02) == []  # said once
    r.add("hand", 5.0, {HAND: hand_at(5.0)}, now=5.0)  # back
    [again] = r.due(now=5.0)
    assert isinstance(again, TrackerSample) and again.t == 5.0
    assert (r.stats.stalls, r.stats.recoveries) == (1, 1)


def test_markers_go_out_between_the_frames_they_belong_between_even_sent_ahead() -> None:
    r = Resampler({"hand": S_HAND}, "hand", 0.0, pass_through=True)
    start1 = TrialMarker(phase="start", trial=1)
    end0 = TrialMarker(phase="end", trial=0)
    r.add_marker(0.0, TrialMarker(phase="start", trial=0))
    r.add_marker(2 * P, start1)  # ahead of its time
    out: list[object] = []
    for k in range(4):
        r.add("hand", k * P, {HAND: hand_at(k * P)}, now=k * P)
        if k == 1:
            r.add_marker(P, end0)  # right after the last frame of trial 0
        out += r.due(now=k * P)
    kinds = [f"{o.marker.phase}{o.marker.trial}" if isinstance(o, TrialMark) else "frame" for o in out]
    assert kinds == ["start0", "frame", "frame", "end0", "start1", "frame", "frame"]
    marks = [o for o in out if isinstance(o, TrialMark)]
    assert [m.t for m in marks] == pytest.approx([0.0, P, 2 * P])  # a start's first frame, an end's last


def test_the_end_of_the_last_trial_goes_out_when_the_hand_stream_stops() -> None:
    r = Resampler({"hand": S_HAND}, "hand", 0.0, pass_through=True)
    r.add("hand", 0.0, {HAND: hand_at(0.0)}, now=0.0)
    r.add_marker(0.0, TrialMarker(phase="end", trial=0))
    assert len(r.due(now=0.0)) == 1  # the frame; the end waits: a frame at its time may follow
    r.stalled(now=STALL_S + 0.01)
    [end] = r.due(now=STALL_S + 0.01)
    assert isinstance(end, TrialMark) and end.marker.phase == "end"


# -- a live source's trials -----------------------------------------------------------------------
def test_live_trials_count_their_frames_and_an_end_out_of_turn_is_an_error() -> None:
    trials = LiveTrials()

    def on(marker: TrialMarker, next_frame: int, stamp: float = 1.0) -> list[TrialInfo] | DecodeError:
        return trials.on_marker(marker, cell="c", session="live", next_frame=next_frame, stamp=stamp)

    start = on(TrialMarker(phase="start", trial=4, to_point=7), 10)
    assert not isinstance(start, DecodeError)
    assert [(i.phase, i.frame_seq, i.trial, i.to_point) for i in start] == [("start", 10, 4, 7)]
    for _ in range(3):
        trials.on_frame()
    wrong = on(TrialMarker(phase="end", trial=5), 13)
    assert (
        isinstance(wrong, DecodeError)
        and wrong.reason is Rejection.OUT_OF_ORDER
        and "trial 4" in wrong.detail
    )
    end = on(TrialMarker(phase="end", trial=4), 13)
    assert not isinstance(end, DecodeError) and [(i.frame_seq, i.frames, i.seq) for i in end] == [(12, 3, 1)]
    again = on(TrialMarker(phase="end", trial=4), 13)
    assert isinstance(again, DecodeError) and "no trial is open" in again.detail
    bad = on(TrialMarker(phase="start", trial=6), 13, stamp=-math.inf)  # no TrialInfo holds it
    assert isinstance(bad, DecodeError) and bad.reason is Rejection.SCHEMA


def test_a_start_while_a_trial_is_open_ends_that_one_first() -> None:
    trials = LiveTrials()
    trials.on_marker(TrialMarker(phase="start", trial=0), cell="c", session="s", next_frame=0, stamp=0.0)
    for _ in range(5):
        trials.on_frame()
    out = trials.on_marker(
        TrialMarker(phase="start", trial=1), cell="c", session="s", next_frame=5, stamp=1.0
    )
    assert not isinstance(out, DecodeError)
    assert [(i.phase, i.trial, i.frame_seq, i.frames) for i in out] == [("end", 0, 4, 5), ("start", 1, 5, 0)]


def test_a_stream_that_never_sends_stalls_and_is_then_not_waited_for() -> None:
    r = Resampler({"hand": S_HAND, "gaze": S_GAZE}, "hand", 0.0, pass_through=True)
    out: list[object] = []
    k = 0
    while k * P <= STALL_S + P:
        r.add("hand", k * P, {HAND: hand_at(k * P)}, now=k * P)
        r.stalled(now=k * P)
        out += r.due(now=k * P)
        k += 1
    frames = [f for f in out if isinstance(f, TrackerSample)]
    assert r.stats.stalls == 1 and len(frames) == k  # every frame, once the gaze is known to be stalled
    assert all(f.gaze_direction is None for f in frames)


def test_a_slow_stream_is_not_waited_for_and_its_value_holds_for_its_own_period() -> None:
    head = TrackerField.HEAD_POSITION
    r = Resampler({"hand": S_HAND, "head": StreamSpec((head,), 0.1)}, "hand", 0.0, pass_through=True)
    r.add("head", 0.0, {head: (1.0, 2.0, 3.0)}, now=0.0)
    out = []
    for k in range(3):  # 0 .. 59 ms: the head's next sample is due at 0.1 s, after each wait
        r.add("hand", k * P, {HAND: hand_at(k * P)}, now=k * P)
        out += r.due(now=k * P)  # none waits: the head's next sample is not due before 0.1 s
    frames = [f for f in out if isinstance(f, TrackerSample)]
    assert [f.head_position for f in frames] == [(1.0, 2.0, 3.0)] * 3


def test_an_end_before_any_frame_carries_its_own_time_and_markers_beyond_the_bound_drop_the_latest() -> None:
    r = Resampler({"hand": S_HAND}, "hand", 0.0, pass_through=True)
    r.add_marker(0.0, TrialMarker(phase="start", trial=0))
    r.add_marker(0.01, TrialMarker(phase="end", trial=0))
    r.add("hand", 1.0, {HAND: hand_at(1.0)}, now=1.0)
    _start, end, frame = r.due(now=1.0)
    assert isinstance(end, TrialMark) and end.t == 0.01 and isinstance(frame, TrackerSample)
    for k in range(70):
        r.add_marker(10.0 + k, TrialMarker(phase="start", trial=k))
    assert r.stats.markers_dropped == 70 - 64
    assert max(m.t for m in r._markers) == 10.0 + 63  # the earliest are kept: they are due first


def test_a_new_set_of_streams_goes_on_from_the_last_frame_with_the_markers_kept() -> None:
    r = Resampler({"hand": S_HAND}, "hand", 0.0, pass_through=True)
    r.add("hand", 0.0, {HAND: hand_at(0.0)}, now=0.0)
    r.due(now=0.0)
    r.add_marker(5.0, TrialMarker(phase="start", trial=3))
    r2 = r.restream({"hand": S_HAND, "gaze": S_GAZE}, "hand", True, now=0.01)
    r2.add("gaze", P, {GAZE: (0.0, 1.0, 0.0)}, now=P)
    r2.add("hand", P, {HAND: hand_at(P)}, now=P)
    [frame] = r2.due(now=P)
    assert isinstance(frame, TrackerSample) and frame.t == P and frame.gaze_direction == (0.0, 1.0, 0.0)
    assert [m.marker.trial for m in r2._markers] == [3] and r2.stats is r.stats

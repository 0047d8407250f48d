"""LSL streams' samples onto the pipeline's 34 Hz frames (pure: times and values in, samples out).

Trackers publish at their own rates (a Vive at 90 Hz, an eye tracker at 120 Hz, a Unity scene at
its frame rate), each stream on its own; the pipeline's contract is one frame every
``FRAME_PERIOD_S``. A hand stream at that rate already (its nominal rate within 5 %, as a UDP
tracker's samples are; a recorded session played out by ``hapticflow lsl-replay``) passes
through: each of its samples is a frame at its own time, the other fields taken at it. Any other
is resampled: frames are ticks on a grid that starts at the hand stream's first sample (and again
at its first sample after a stall); a tick leaves once the hand stream has a sample at or after
it (the latency of a 90 Hz tracker is at most its period, 11 ms), each field linearly
interpolated between the samples either side (a quaternion and the gaze ray normalised).

A stream behind the hand is waited for up to ``MAX_WAIT_S`` of arrivals, then its newest value is
held for at most ``HOLD_S``; a field with no sample near the frame is absent from it.

Trial markers go out between the frames their times fall between: a start before the tick nearest
it, an end after the tick nearest it (a marker may come ahead of its time: it waits for its frame).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Final

from schemas.lsl import TrackerField, TrialMarker
from schemas.timing import FRAME_PERIOD_S
from services.dataio.samples import TrackerSample
from services.tracker_bridge.core import TrialMark

# A sample within this of a tick is at it: a session's stamps moved onto LSL's clock differ from
# the grid by float rounding (~1e-11 s); the fastest trackers sample every 1e-3 s.
AT_TICK_S: Final = 1e-4
# Interpolation bridges at most this between two samples of a field (3.4 frames at 34 Hz):
# beyond it the field was lost (a blink lasts 0.1-0.4 s) and is not made up.
MAX_GAP_S: Final = 0.1
# A stream behind the hand: its newest value held for one frame, or one of its own periods if it is
# slower (a 10 Hz head tracker's value holds for 0.1 s): no older than the contract's period.
HOLD_S: Final = FRAME_PERIOD_S
# Of arrival time, for a stream whose next sample is due by then: half a frame, so a frame waiting
# for a lagging eye tracker still leaves before the next is due (DESIGN.md's per-frame budget).
MAX_WAIT_S: Final = FRAME_PERIOD_S / 2
# A stream with no sample for this long has stalled (8.5 frames: half the executor's 0.5 s stale
# timeout, so the bridge says so before the robot holds); the hand's restarts the grid.
STALL_S: Final = 0.25
KEPT_S: Final = 1.0  # of each field's samples behind the newest (interpolation needs ~2)
MAX_MARKERS: Final = 64  # markers waiting for their frames; more and the oldest go (counted)

Value = tuple[float, ...]
Item = TrackerSample | TrialMark


@dataclass(frozen=True)
class StreamSpec:
    """A stream's fields and its sampling period (None: irregular, never waited for)."""

    fields: tuple[TrackerField, ...]
    period_s: float | None = None

    @classmethod
    def of(cls, fields: tuple[TrackerField, ...], nominal_hz: float) -> StreamSpec:
        return cls(fields, 1.0 / nominal_hz if nominal_hz > 0 else None)


@dataclass
class _Stream:
    spec: StreamSpec
    last_arrival: float  # since it was added: a stream that never sends stalls too
    newest_t: float = -math.inf
    stalled: bool = False

    def hold_s(self) -> float:
        return max(HOLD_S, self.spec.period_s or 0.0)


@dataclass(frozen=True)
class _Marker:
    t: float
    marker: TrialMarker

    def before(self, tick: float, period: float) -> bool:
        """Whether it goes out before the frame at ``tick``."""
        if self.marker.phase == "start":
            return self.t <= tick + period / 2
        return self.t < tick - period / 2


@dataclass
class ResampleStats:
    ticks: int = 0
    ticks_without_hand: int = 0  # ticks with no hand sample near them: no frame
    held_values: int = 0  # a lagging stream's newest value held onto a tick
    stalls: int = 0
    recoveries: int = 0
    markers_late: int = 0  # a marker that came after the frames it belonged before
    markers_dropped: int = 0


@dataclass
class Resampler:
    """Streams (each its fields and rate) in; frames at ``period`` and markers out, in order."""

    streams: dict[str, StreamSpec]
    hand_stream: str
    started: float  # when the streams were opened (arrival clock)
    pass_through: bool = False  # the hand stream is at the contract's rate: each sample a frame
    period: float = FRAME_PERIOD_S
    stats: ResampleStats = field(default_factory=ResampleStats)
    _streams: dict[str, _Stream] = field(init=False)
    _tracks: dict[TrackerField, deque[tuple[float, Value | None]]] = field(init=False)
    _hold: dict[TrackerField, float] = field(init=False)
    _next_tick: float | None = None
    _last_tick: float = -math.inf
    _ready_at: float | None = None  # when the hand first covered the next tick (waiting for others)
    _markers: list[_Marker] = field(default_factory=list)
    _hand_times: deque[float] = field(default_factory=deque)  # pass-through: the frames to come

    def __post_init__(self) -> None:
        self._streams = {name: _Stream(spec, self.started) for name, spec in self.streams.items()}
        self._tracks = {f: deque() for spec in self.streams.values() for f in spec.fields}
        self._hold = {f: s.hold_s() for s in self._streams.values() for f in s.spec.fields}  # per field, once

    def restream(
        self, streams: dict[str, StreamSpec], hand_stream: str, pass_through: bool, now: float
    ) -> Resampler:
        """A resampler of another set of streams (one came, went or changed) that goes on from this
        one: its markers, its counts, its last frame (the next is after it) and the samples of the
        fields that stay with the stream they came from."""
        new = Resampler(streams, hand_stream, now, pass_through, self.period, self.stats)
        new._markers, new._last_tick = self._markers, self._last_tick
        if hand_stream == self.hand_stream and pass_through == self.pass_through:  # the grid goes on
            new._next_tick, new._hand_times = self._next_tick, self._hand_times
        for name, spec in streams.items():
            old = self.streams.get(name)
            if old is not None and old.fields == spec.fields:
                for f in spec.fields:
                    new._tracks[f] = self._tracks[f]
                new._streams[name].newest_t = self._streams[name].newest_t
        return new

    def add(self, stream: str, t: float, values: dict[TrackerField, Value | None], now: float) -> None:
        """One sample of ``stream`` at ``t`` (its clock, checked to increase), arrived at ``now``."""
        s = self._streams[stream]
        if s.stalled:
            s.stalled = False
            self.stats.recoveries += 1
            if stream == self.hand_stream:
                self._next_tick, self._ready_at = None, None  # the grid starts again at this sample
                self._hand_times.clear()
        s.newest_t, s.last_arrival = t, now
        for name, value in values.items():
            track = self._tracks[name]
            track.append((t, value))
            while len(track) > 2 and track[1][0] < t - KEPT_S:
                track.popleft()
        if stream == self.hand_stream and values.get(TrackerField.HAND):
            if self.pass_through:
                if t > self._last_tick:
                    self._hand_times.append(t)
                    self._next_tick = self._hand_times[0]
            elif self._next_tick is None:
                self._next_tick = max(t, self._last_tick + self.period)

    def add_marker(self, t: float, marker: TrialMarker) -> None:
        self._markers.append(_Marker(t, marker))
        self._markers.sort(key=lambda m: (m.t, m.marker.phase != "end"))  # an end before a start at one t
        if len(self._markers) > MAX_MARKERS:  # the one furthest ahead goes: the others are due first
            self._markers.pop()
            self.stats.markers_dropped += 1

    def last_arrival(self, stream: str) -> float:
        return self._streams[stream].last_arrival

    def stalled(self, now: float) -> list[str]:
        """The streams that stalled since the last call (no sample for ``STALL_S``)."""
        newly = []
        for name, s in self._streams.items():
            if not s.stalled and now - s.last_arrival > STALL_S:
                s.stalled = True
                newly.append(name)
                self.stats.stalls += 1
        return newly

    def due(self, now: float) -> list[Item]:
        """The frames and markers that can go out at ``now``."""
        out: list[Item] = []
        hand = self._streams[self.hand_stream]
        while self._next_tick is not None:
            tick = self._next_tick
            self._markers_before(tick, out)
            if hand.stalled or hand.newest_t < tick - AT_TICK_S:
                break
            if any(self._awaited(s, tick) for s in self._streams.values()):
                if self._ready_at is None:
                    self._ready_at = now
                if now - self._ready_at < MAX_WAIT_S:
                    break
            self._ready_at = None
            self.stats.ticks += 1
            sample = self._sample_at(tick)
            if sample is None:
                self.stats.ticks_without_hand += 1
            else:
                out.append(sample)
            self._last_tick, self._next_tick = tick, self._after(tick)
        if hand.stalled:  # no frame is coming: the trial's end goes out now
            while self._markers and self._markers[0].marker.phase == "end":
                out.append(self._pop_marker(self._last_tick))
        return out

    def _after(self, tick: float) -> float | None:
        if not self.pass_through:
            return tick + self.period
        self._hand_times.popleft()
        return self._hand_times[0] if self._hand_times else None

    @staticmethod
    def _awaited(s: _Stream, tick: float) -> bool:
        """Whether ``tick`` waits for ``s``: behind it, not stalled, its next sample due within
        the wait (a slower stream's value is held instead)."""
        if s.stalled or s.newest_t >= tick - AT_TICK_S or s.spec.period_s is None:
            return False
        return s.newest_t + s.spec.period_s <= tick + MAX_WAIT_S

    def _markers_before(self, tick: float, out: list[Item]) -> None:
        while self._markers and self._markers[0].before(tick, self.period):
            out.append(
                self._pop_marker(tick if self._markers[0].marker.phase == "start" else self._last_tick)
            )

    def _pop_marker(self, frame_t: float) -> TrialMark:
        """The next marker, with the time of its frame (a start's next, an end's last)."""
        m = self._markers.pop(0)
        if m.t < self._last_tick - self.period / 2 and m.marker.phase == "start":
            self.stats.markers_late += 1
        return TrialMark(m.marker, frame_t if math.isfinite(frame_t) else m.t)  # an end before any frame

    def _sample_at(self, tick: float) -> TrackerSample | None:
        hold = self._hold
        values = {name: self._value_at(track, tick, name, hold[name]) for name, track in self._tracks.items()}
        hand = values.pop(TrackerField.HAND, None)
        if hand is None:
            return None
        return TrackerSample(t=tick, hand=hand, **{str(k): v for k, v in values.items()})  # type: ignore[arg-type]

    def _value_at(
        self, track: deque[tuple[float, Value | None]], tick: float, name: TrackerField, hold_s: float
    ) -> Value | None:
        before: tuple[float, Value | None] | None = None
        after: tuple[float, Value | None] | None = None
        for t, value in reversed(track):
            if t >= tick - AT_TICK_S:
                after = (t, value)
            else:
                before = (t, value)
                break
        if after is not None and abs(after[0] - tick) <= AT_TICK_S:
            return after[1]
        if before is None or before[1] is None:
            return None
        if after is None:
            if tick - before[0] <= hold_s:
                self.stats.held_values += 1
                return before[1]
            return None
        if after[1] is None or after[0] - before[0] > max(MAX_GAP_S, 2 * hold_s):
            return None
        w = (tick - before[0]) / (after[0] - before[0])
        return _blend(before[1], after[1], w, name)


def _blend(a: Value, b: Value, w: float, name: TrackerField) -> Value:
    if name is TrackerField.HEAD_ORIENTATION and sum(x * y for x, y in zip(a, b, strict=True)) < 0:
        b = tuple(-x for x in b)  # q and -q are one rotation: blend along the shorter way
    value = tuple(x + (y - x) * w for x, y in zip(a, b, strict=True))
    if name in (TrackerField.HEAD_ORIENTATION, TrackerField.GAZE_DIRECTION):
        norm = math.sqrt(sum(x * x for x in value))
        if norm > 0:
            value = tuple(x / norm for x in value)
    return value

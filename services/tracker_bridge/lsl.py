"""The live tracker as Lab Streaming Layer streams (``--source lsl``): liblsl's side of it.

Each selector (``lsl_layout.py``) has a resolver of its own in liblsl's background
(``ContinuousResolver``): looking for a stream never holds the frames up. A stream found is
checked against its own metadata and against the streams open already (no field from two), and
read through an inlet with LSL's clock correction (``proc_clocksync``: each sample's time moved
onto this machine's ``local_clock`` by the offset liblsl keeps measuring). Each sample is checked
(finite, within the tracker's bounds, time moving forward and not ahead of its arrival:
``live_checks.LiveClock``, one per selector, kept across reopenings) and resampled onto the 34 Hz
frames (``resample.py``). Frames go out while the streams carrying the hand are open, whatever
else is missing. A stream that stalls is said so (counted; without frames the executor holds the
robot); an inlet recovers a stream that comes back with its ``source_id`` by itself, and a stream
stalled ``REOPEN_S`` that no longer resolves is closed and looked for anew (a sender restarted
without a ``source_id``, or one of another shape: the resampler then follows the new set).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import pylsl

from schemas.codec import DecodeError, Rejection
from schemas.lsl import MARKERS_TYPE, TrackerField, parse_marker
from schemas.timing import FRAME_RATE_HZ
from services.dataio.samples import MAX_ABS_STAMP_S
from services.tracker_bridge.core import Reading
from services.tracker_bridge.live import BadSample, checked_vector
from services.tracker_bridge.live_checks import LiveClock
from services.tracker_bridge.lsl_layout import (
    Layout,
    StreamDescription,
    StreamRefused,
    StreamSelector,
    check_layouts,
    layout_of,
)
from services.tracker_bridge.resample import STALL_S, Resampler, ResampleStats, StreamSpec

log = logging.getLogger(__name__)

FORMATS: Final = {
    pylsl.cf_float32: "float32",
    pylsl.cf_double64: "double64",
    pylsl.cf_string: "string",
    pylsl.cf_int32: "int32",
    pylsl.cf_int16: "int16",
    pylsl.cf_int8: "int8",
    pylsl.cf_int64: "int64",
}
RATE_TOLERANCE: Final = 0.05  # a hand stream this near 34 Hz passes through (live_checks' rate bound)
# A stream stalled this long that its resolver no longer sees is closed and looked for anew: past
# the resampler's stall (0.25 s), and about liblsl's own recovery's timeout (lsl_api.cfg's
# TimeoutWatchdog 2 s, README of liblsl's configuration).
REOPEN_S: Final = 2.0
# liblsl's continuous resolver asks the network every 0.5 s (lsl_api.cfg ContinuousResolveInterval):
# a missing stream's resolver is read as often, and a stream it has not seen for five of its rounds
# is forgotten (pylsl's default, 5 s, would keep a vanished stream twice as long).
LOOK_EVERY_S: Final = 0.5
FORGET_S: Final = 2.5
OPEN_TIMEOUT_S: Final = 1.0  # for a found stream's full description, its connection and first clock offset
# The hand inlet's wait for a first sample per turn (it returns at once when one comes: min_samples=1),
# so the loop checks for shutdown and the other streams about every 2 ms.
PULL_WAIT_S: Final = 0.002
MAX_CHUNK: Final = 256  # samples pulled at once per inlet (7 s of 34 Hz)
INLET_BUFFER_S: Final = 2  # liblsl keeps at most this much of a stream we fall behind on (s): REOPEN_S
IDLE_S: Final = 0.05  # a turn with no hand stream open waits this long (the bridge's poll period)


def describe(info: Any) -> StreamDescription:
    labels = info.get_channel_labels()
    return StreamDescription(
        name=info.name(),
        type=info.type(),
        source_id=info.source_id(),
        channel_count=info.channel_count(),
        channel_format=FORMATS.get(info.channel_format(), f"format {info.channel_format()}"),
        nominal_srate=info.nominal_srate(),
        labels=tuple(labels) if labels else None,
    )


@dataclass
class _Open:
    """A stream being read: its inlet, its layout (None: the marker stream)."""

    inlet: Any
    uid: str
    desc: StreamDescription
    layout: Layout | None
    opened_at: float

    @property
    def has_hand(self) -> bool:
        return self.layout is not None and TrackerField.HAND in self.layout.fields

    def close(self) -> None:
        try:
            self.inlet.close_stream()
        except Exception:  # liblsl's error closing a lost stream: it is closed either way
            log.debug("closing %s", self.desc, exc_info=True)


@dataclass
class _Want:
    """A selector, its resolver and the stream it has open, if any."""

    selector: StreamSelector
    markers: bool
    resolver: Any
    opened: _Open | None = None
    next_look: float = -math.inf
    clock: LiveClock = field(default_factory=LiveClock)

    @property
    def key(self) -> str:
        return str(self.selector)


@dataclass
class LslCounts:
    opened: int = 0
    refused: int = 0
    open_failed: int = 0
    reopened: int = 0


class LslSource:
    """``LiveSource`` over LSL inlets: ``samples`` yields resampled frames, markers and bad samples."""

    def __init__(
        self,
        streams: Sequence[StreamSelector],
        markers: StreamSelector | None,
        session_id: str = "live",
        resolve_s: float = OPEN_TIMEOUT_S,
        now: Callable[[], float] = pylsl.local_clock,  # the clock LSL's corrected times are on
    ) -> None:
        self.session_id = session_id
        self.open_timeout_s, self.now = resolve_s, now
        wanted = [(s, False) for s in streams] + ([(markers, True)] if markers is not None else [])
        self._wants = [
            _Want(s, m, pylsl.ContinuousResolver(s.prop, s.value, forget_after=FORGET_S)) for s, m in wanted
        ]
        self.counts = LslCounts()
        self._refused: set[str] = set()  # uids of streams refused (said once, not tried again)
        self.resampler: Resampler | None = None
        self._stats = ResampleStats()  # across the resamplers, as the streams come and go
        self._all_open = False

    # -- finding streams ---------------------------------------------------------------------
    def _look(self, now: float) -> bool:
        """Open what a missing stream's resolver has found; True if the set of streams changed."""
        changed = False
        for want in self._wants:
            if want.opened is not None or now < want.next_look:
                continue
            want.next_look = now + LOOK_EVERY_S
            opened = self._open_best(want, want.resolver.results())
            if opened is not None:
                want.opened = opened
                self.counts.opened += 1
                changed = True
                carries = ", ".join(opened.layout.fields) if opened.layout else "trial markers"
                log.info("reading %s: %s", opened.desc, carries)
        all_open = all(w.opened is not None for w in self._wants)
        if all_open and not self._all_open:
            log.info(
                "LSL streams resolved: %s", ", ".join(str(w.opened.desc) for w in self._wants if w.opened)
            )
        self._all_open = all_open
        return changed

    def _open_best(self, want: _Want, infos: Sequence[Any]) -> _Open | None:
        """The best of the streams ``want``'s selector matches: one that adds fields no open stream
        carries (the hand first), checked against its metadata; the rest are refused with why."""
        fitting: list[_Open] = []
        carried = {f for w in self._wants if w.opened and w.opened.layout for f in w.opened.layout.fields}
        for info in infos:
            uid = info.uid()
            if uid in self._refused:
                continue
            candidate = self._candidate(want, info, uid)
            if candidate is None:
                continue
            if candidate.layout is not None:
                others = [w.opened.layout for w in self._wants if w.opened and w.opened.layout]
                try:
                    check_layouts([*others, candidate.layout], need_hand=False)
                except StreamRefused as refused:
                    self._refuse(uid, str(refused))
                    candidate.close()
                    continue
            fitting.append(candidate)
        if not fitting:
            return None

        def rank(o: _Open) -> tuple[bool, int]:
            new = set(o.layout.fields) - carried if o.layout else set()
            return (TrackerField.HAND in new, len(new))

        fitting.sort(key=rank, reverse=True)
        chosen, rest = fitting[0], fitting[1:]
        for other in rest:
            log.warning("%s matches %s too: reading %s", want.selector, other.desc, chosen.desc)
            other.close()
        try:
            chosen.inlet.open_stream(timeout=self.open_timeout_s)
            chosen.inlet.time_correction(timeout=self.open_timeout_s)  # the first offset, before samples
        except (pylsl.TimeoutError, pylsl.LostError) as exc:
            self.counts.open_failed += 1
            log.warning("could not connect to %s (%s): trying again", chosen.desc, type(exc).__name__)
            chosen.close()
            return None
        return chosen

    def _candidate(self, want: _Want, info: Any, uid: str) -> _Open | None:
        """An inlet on ``info`` with its full description, or None (refused, or unreachable)."""
        try:
            inlet = pylsl.StreamInlet(
                info, max_buflen=INLET_BUFFER_S, recover=True, processing_flags=pylsl.proc_clocksync
            )
            desc = describe(inlet.info(timeout=self.open_timeout_s))  # with its <desc>: the labels
        except (pylsl.TimeoutError, pylsl.LostError, RuntimeError) as exc:
            # found by multicast, not reachable over TCP (a firewall), or gone meanwhile
            self.counts.open_failed += 1
            log.warning("could not open LSL stream %r: %s: %s", info.name(), type(exc).__name__, exc)
            return None
        try:
            if want.markers:
                if desc.channel_format != "string" or desc.channel_count != 1:
                    raise StreamRefused(
                        f"{desc}: a marker stream is one string channel ({MARKERS_TYPE}), not"
                        f" {desc.channel_count} of {desc.channel_format}"
                    )
                layout = None
            else:
                layout = layout_of(desc, want.selector)
        except StreamRefused as refused:
            self._refuse(uid, str(refused))
            inlet.close_stream()
            return None
        return _Open(inlet, uid, desc, layout, self.now())

    def _refuse(self, uid: str, why: str) -> None:
        self._refused.add(uid)
        self.counts.refused += 1
        log.error("refusing %s", why)

    def _close(self, want: _Want, why: str) -> None:
        assert want.opened is not None
        log.warning("%s %s: looking for it anew", want.opened.desc, why)
        want.opened.close()
        want.opened, want.next_look = None, -math.inf
        self.counts.reopened += 1

    def _restream(self, now: float) -> None:
        """The resampler of the streams open now (None while none carries the hand)."""
        numeric = [w for w in self._wants if w.opened is not None and w.opened.layout is not None]
        hand = next((w for w in numeric if w.opened is not None and w.opened.has_hand), None)
        if hand is None or hand.opened is None:
            if self.resampler is not None:
                log.warning("no LSL stream carries the hand: no frames until one does")
            self.resampler = None
            return
        specs = {
            w.key: StreamSpec.of(tuple(w.opened.layout.fields), w.opened.desc.nominal_srate)
            for w in numeric
            if w.opened is not None and w.opened.layout is not None
        }
        rate = hand.opened.desc.nominal_srate
        passing = abs(rate - FRAME_RATE_HZ) <= RATE_TOLERANCE * FRAME_RATE_HZ
        if self.resampler is None:
            self.resampler = Resampler(specs, hand.key, now, passing, stats=self._stats)
        else:
            self.resampler = self.resampler.restream(specs, hand.key, passing, now)

    # -- reading -----------------------------------------------------------------------------
    def samples(self) -> Iterator[Reading | None]:
        while True:
            now = self.now()
            if self._look(now):
                self._restream(now)
            if self.resampler is None:
                time.sleep(IDLE_S)
                yield None
                continue
            yield from self._turn()

    def _turn(self) -> Iterator[Reading | None]:
        assert self.resampler is not None
        got, changed = 0, False
        opened = sorted(
            (w for w in self._wants if w.opened), key=lambda w: not (w.opened and w.opened.has_hand)
        )
        for want in opened:
            assert want.opened is not None
            try:
                chunk, stamps = want.opened.inlet.pull_chunk(
                    timeout=PULL_WAIT_S if want.opened.has_hand else 0.0, max_samples=MAX_CHUNK, min_samples=1
                )
            except pylsl.LostError:  # not recoverable (no source_id): look for it again
                self._close(want, "lost")
                changed = True
                continue
            now = self.now()
            for values, t in zip(chunk, stamps, strict=True):
                got += 1
                bad = self._take(want, values, t, now)
                if bad is not None:
                    yield Reading(bad, now)
        now = self.now()
        for name in self.resampler.stalled(now):
            log.warning("LSL stream %r stalled: no sample for %.2f s", name, STALL_S)
        for want in self._wants:
            if want.opened is not None and want.opened.layout is not None and self._gone(want, now):
                self._close(want, f"silent for {REOPEN_S:g} s and no longer on the network")
                changed = True
        if changed:
            self._restream(now)
            if self.resampler is None:
                return
        items = self.resampler.due(now)
        for item in items:
            yield Reading(item, now)
        if not got and not items:
            yield None

    def _gone(self, want: _Want, now: float) -> bool:
        """Silent ``REOPEN_S`` (a silent stream still on the network stays open)."""
        assert want.opened is not None and self.resampler is not None
        silent = now - max(self.resampler.last_arrival(want.key), want.opened.opened_at)
        return silent > REOPEN_S and want.opened.uid not in {i.uid() for i in want.resolver.results()}

    def _take(self, want: _Want, values: Sequence[Any], t: float, now: float) -> ValueError | None:
        """One sample into the resampler, or why it is not taken."""
        assert self.resampler is not None and want.opened is not None
        name, layout = want.opened.desc.name, want.opened.layout
        if not math.isfinite(t) or abs(t) > MAX_ABS_STAMP_S:
            return DecodeError(Rejection.NON_FINITE, f"{name}: time stamp {t!r}")
        if layout is None:  # a marker may come ahead of its time: it waits for its frame
            try:
                marker = parse_marker(str(values[0]))
            except DecodeError as err:
                return DecodeError(err.reason, f"{name}: {err.detail}")
            self.resampler.add_marker(t, marker)
            return None
        if len(values) != want.opened.desc.channel_count:  # a recovered stream of another shape
            return DecodeError(
                Rejection.SCHEMA, f"{name}: {len(values)} channels, not {want.opened.desc.channel_count}"
            )
        try:
            fields = layout.values(values)
            if TrackerField.HAND in fields and fields[TrackerField.HAND] is None:
                return DecodeError(Rejection.NON_FINITE, f"{name}: the hand is NaN (tracking lost)")
            for f, value in fields.items():
                if value is not None:
                    fields[f] = checked_vector(list(value), len(value), str(f))
        except BadSample as bad:
            return BadSample(bad.reason, f"{name}: {bad.detail}")
        judged = want.clock.judge(t, now)
        if isinstance(judged, DecodeError):
            return DecodeError(judged.reason, f"{name}: {judged.detail}")
        self.resampler.add(want.key, judged[0], fields, now)
        return None

    def status(self) -> dict[str, int]:
        out = {
            "lsl_streams_open": sum(w.opened is not None for w in self._wants),
            "lsl_streams_opened": self.counts.opened,
            "lsl_streams_refused": self.counts.refused,
            "lsl_open_failed": self.counts.open_failed,
            "lsl_reopened": self.counts.reopened,
        }
        s = self._stats
        out |= {
            "lsl_stalls": s.stalls,
            "lsl_recoveries": s.recoveries,
            "lsl_ticks_without_hand": s.ticks_without_hand,
            "lsl_held_values": s.held_values,
            "lsl_markers_late": s.markers_late,
            "lsl_markers_dropped": s.markers_dropped,
        }
        return out

    def close(self) -> None:
        for want in self._wants:
            if want.opened is not None:
                want.opened.close()
                want.opened = None

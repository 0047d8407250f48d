"""The live tracker as Lab Streaming Layer streams (``--source lsl``): liblsl's side of it.

The streams are resolved by their selectors (``lsl_layout.py``), checked against their own
metadata, and read through inlets with LSL's clock correction (``proc_clocksync``: each sample's
time moved onto this machine's ``local_clock``, which is ``time.monotonic``'s clock on Linux, by
the offset liblsl keeps measuring). Each sample is checked (finite, within the tracker's bounds,
time moving forward and not ahead of its arrival: ``live_checks.LiveClock``) and resampled onto
the 34 Hz frames (``resample.py``). A stream not found yet is looked for again every
``resolve_s``; one that stalls is said so (counted, and without frames the executor holds the
robot); an inlet recovers a stream that comes back with its ``source_id`` by itself, and a stream
stalled ``REOPEN_S`` is resolved anew (a restarted sender without a ``source_id``).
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
from services.tracker_bridge.resample import STALL_S, Resampler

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
REOPEN_S: Final = 2.0  # a stream stalled this long is resolved anew
PULL_WAIT_S: Final = 0.002  # the hand inlet's wait for a sample per turn: the resampler's latency floor
MAX_CHUNK: Final = 256  # samples pulled at once per inlet (7 s of 34 Hz)
INLET_BUFFER_S: Final = 2  # liblsl keeps at most this much of a stream we fall behind on (s)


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
    """A stream being read: its inlet, its layout (None: the marker stream) and its clock."""

    selector: StreamSelector
    inlet: Any
    desc: StreamDescription
    layout: Layout | None
    opened_at: float
    clock: LiveClock = field(default_factory=LiveClock)

    @property
    def key(self) -> str:
        return str(self.selector)

    @property
    def has_hand(self) -> bool:
        return self.layout is not None and TrackerField.HAND in self.layout.fields


@dataclass
class LslCounts:
    resolves: int = 0
    refused: int = 0
    reopened: int = 0


class LslSource:
    """``LiveSource`` over LSL inlets: ``samples`` yields resampled frames, markers and bad samples."""

    def __init__(
        self,
        streams: Sequence[StreamSelector],
        markers: StreamSelector | None,
        session_id: str = "live",
        resolve_s: float = 1.0,
        now: Callable[[], float] = time.monotonic,
    ) -> None:
        self.session_id = session_id
        self.selectors, self.marker_selector = list(streams), markers
        self.resolve_s, self.now = resolve_s, now
        self.counts = LslCounts()
        self._open: dict[StreamSelector, _Open] = {}
        self._refused: set[str] = set()  # uids said so once
        self.resampler: Resampler | None = None
        self.ready = False

    # -- resolving --------------------------------------------------------------------------
    def _find(self, selector: StreamSelector, markers: bool) -> _Open | None:
        self.counts.resolves += 1
        fitting: list[_Open] = []
        for info in pylsl.resolve_byprop(selector.prop, selector.value, minimum=1, timeout=self.resolve_s):
            inlet = pylsl.StreamInlet(
                info, max_buflen=INLET_BUFFER_S, recover=True, processing_flags=pylsl.proc_clocksync
            )
            full = inlet.info(timeout=self.resolve_s)  # with its <desc>: the channel labels
            desc = describe(full)
            try:
                layout = None if markers else layout_of(desc, selector)
                if markers and (desc.channel_format != "string" or desc.channel_count != 1):
                    raise StreamRefused(
                        f"{desc}: a marker stream is one string channel ({MARKERS_TYPE}), not"
                        f" {desc.channel_count} of {desc.channel_format}"
                    )
            except StreamRefused as refused:
                if full.uid() not in self._refused:
                    self._refused.add(full.uid())
                    self.counts.refused += 1
                    log.error("refusing %s", refused)
                inlet.close_stream()
                continue
            fitting.append(_Open(selector, inlet, desc, layout, self.now()))
            if len(fitting) > 1:
                log.warning("%s matches more than one stream: reading %s", selector, desc)
        if not fitting:
            return None
        chosen = fitting[-1]
        chosen.inlet.open_stream(timeout=self.resolve_s)
        chosen.inlet.time_correction(timeout=self.resolve_s)  # the first offset, before samples come
        return chosen

    def _resolve(self) -> bool:
        """Open every stream not open yet; True once all are."""
        wanted = [(s, False) for s in self.selectors]
        if self.marker_selector is not None:
            wanted.append((self.marker_selector, True))
        for selector, markers in wanted:
            if selector in self._open:
                continue
            found = self._find(selector, markers)
            if found is None:
                log.warning(
                    "no LSL stream %s on the network yet (looked %.1f s); still looking",
                    selector,
                    self.resolve_s,
                )
                return False
            self._open[selector] = found
            log.info("reading %s: %s", found.desc, found.layout.fields if found.layout else "trial markers")
        if self.resampler is None:
            layouts = [o.layout for o in self._open.values() if o.layout is not None]
            check_layouts(layouts)
            streams = [o for o in self._open.values() if o.layout is not None]
            hand = next(o for o in streams if o.has_hand)
            self.resampler = Resampler(
                {o.key: tuple(o.layout.fields) for o in streams if o.layout},
                hand.key,
                pass_through=abs(hand.desc.nominal_srate - FRAME_RATE_HZ) <= RATE_TOLERANCE * FRAME_RATE_HZ,
            )
        return True

    # -- reading -----------------------------------------------------------------------------
    def samples(self) -> Iterator[Reading | None]:
        while True:
            try:
                if not self._resolve():
                    yield None
                    continue
            except StreamRefused as refused:  # two streams for one field, or none for the hand
                log.error("the LSL streams cannot be read together: %s", refused)
                self._close_all()
                yield None
                continue
            if not self.ready:
                self.ready = True
                log.info("LSL streams resolved: %s", ", ".join(str(o.desc) for o in self._open.values()))
            yield from self._turn()

    def _turn(self) -> Iterator[Reading | None]:
        assert self.resampler is not None
        got = 0
        for opened in sorted(self._open.values(), key=lambda o: not o.has_hand):
            wait = PULL_WAIT_S if opened.has_hand else 0.0
            try:
                chunk, stamps = opened.inlet.pull_chunk(timeout=wait, max_samples=MAX_CHUNK)
            except pylsl.LostError:  # not recoverable (no source_id): look for it again
                self._reopen(opened)
                continue
            now = self.now()
            for values, t in zip(chunk, stamps, strict=True):
                got += 1
                bad = self._take(opened, values, t, now)
                if bad is not None:
                    yield Reading(bad, now)
        now = self.now()
        for name in self.resampler.stalled(now):
            log.warning("LSL stream %r stalled: no sample for %.2f s", name, STALL_S)
        for opened in list(self._open.values()):
            if opened.layout is not None and self._stalled_for(opened, now) > REOPEN_S:
                self._reopen(opened)
        items = self.resampler.due(now)
        for item in items:
            yield Reading(item, now)
        if not got and not items:
            yield None

    def _take(self, opened: _Open, values: Sequence[Any], t: float, now: float) -> ValueError | None:
        """One sample into the resampler, or why it is not taken."""
        assert self.resampler is not None
        if not math.isfinite(t) or abs(t) > MAX_ABS_STAMP_S:
            return DecodeError(Rejection.NON_FINITE, f"{opened.desc.name}: time stamp {t!r}")
        if opened.layout is None:  # a marker may come ahead of its time: it waits for its frame
            try:
                marker = parse_marker(str(values[0]))
            except DecodeError as err:
                return DecodeError(err.reason, f"{opened.desc.name}: {err.detail}")
            self.resampler.add_marker(t, marker)
            return None
        if len(values) != opened.desc.channel_count:  # liblsl keeps the count: a stream changed under us
            return DecodeError(
                Rejection.SCHEMA,
                f"{opened.desc.name}: {len(values)} channels, not {opened.desc.channel_count}",
            )
        try:
            fields = opened.layout.values(values)
            if TrackerField.HAND in fields and fields[TrackerField.HAND] is None:
                return DecodeError(
                    Rejection.NON_FINITE, f"{opened.desc.name}: the hand is NaN (tracking lost)"
                )
            for name, value in fields.items():
                if value is not None:
                    fields[name] = checked_vector(list(value), len(value), str(name))
        except BadSample as bad:
            return BadSample(bad.reason, f"{opened.desc.name}: {bad.detail}")
        judged = opened.clock.judge(t, now)
        if isinstance(judged, DecodeError):
            return DecodeError(judged.reason, f"{opened.desc.name}: {judged.detail}")
        self.resampler.add(opened.key, judged[0], fields, now)
        return None

    def _stalled_for(self, opened: _Open, now: float) -> float:
        assert self.resampler is not None
        return now - max(self.resampler.last_arrival(opened.key), opened.opened_at)

    def _reopen(self, opened: _Open) -> None:
        log.warning("LSL stream %s lost: resolving it anew", opened.desc)
        self.counts.reopened += 1
        opened.inlet.close_stream()
        del self._open[opened.selector]

    def _close_all(self) -> None:
        for opened in self._open.values():
            opened.inlet.close_stream()
        self._open.clear()
        self.resampler = None

    def status(self) -> dict[str, int]:
        out = {
            "lsl_streams_open": len(self._open),
            "lsl_resolves": self.counts.resolves,
            "lsl_streams_refused": self.counts.refused,
            "lsl_reopened": self.counts.reopened,
        }
        if self.resampler is not None:
            s = self.resampler.stats
            out |= {
                "lsl_stalls": s.stalls,
                "lsl_recoveries": s.recoveries,
                "lsl_ticks_without_hand": s.ticks_without_hand,
                "lsl_held_values": s.held_values,
                "lsl_markers_late": s.markers_late,
            }
        return out

    def close(self) -> None:
        self._close_all()

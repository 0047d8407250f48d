"""A recorded session played out as Lab Streaming Layer streams (``hapticflow lsl-replay``).

What a lab's scene and trackers would publish: the tracker's fields as one numeric stream
(``<prefix>-tracker``, type MoCap) or split as devices publish them (``<prefix>-hand`` and
``<prefix>-head``, MoCap; ``<prefix>-gaze``, Gaze), every channel labelled as ``schemas/lsl.py``
says, and the trials as JSON markers (``<prefix>-trials``, Markers). Each frame is pushed at its
own time on LSL's clock (``local_clock``), the session's spacing kept; an absent field is NaN. At
another ``rate_hz`` the frames go out as a tracker at that rate samples them (``lsl_rate.py``). A
trial's start marker goes out as soon as the trial before has ended, stamped with its first
frame's time (a marker names when, not when it was sent), its end marker right after its last
frame. LabRecorder records them as any other streams; ``--source lsl`` reads them back.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import pylsl

from schemas.lsl import (
    DEFAULT_PREFIX,
    GAZE_TYPE,
    LABELS,
    MARKERS_TYPE,
    MOCAP_TYPE,
    TrackerField,
    TrialMarker,
    marker_text,
    stream_name,
)
from schemas.messages import TrackerFrame, TrialInfo
from schemas.timing import FRAME_RATE_HZ
from services.dataio.lsl_rate import RateSample, Values, at_session_rate, check_rate, frame_values, resampled
from services.dataio.sessions import SessionFile, load_session

LEAD_IN_S: Final = 0.2  # between the consumers being there and the first frame
LINGER_S: Final = 1.0  # the outlets stay after the last frame, so inlets get it before they go
SPLIT: Final[dict[str, tuple[str, tuple[TrackerField, ...]]]] = {
    "hand": (MOCAP_TYPE, (TrackerField.HAND, TrackerField.HAND_VELOCITY)),
    "head": (MOCAP_TYPE, (TrackerField.HEAD_POSITION, TrackerField.HEAD_ORIENTATION)),
    "gaze": (GAZE_TYPE, (TrackerField.GAZE_DIRECTION,)),
}
UNITS: Final = {
    TrackerField.HAND: "meters",
    TrackerField.HAND_VELOCITY: "meters/second",
    TrackerField.HEAD_POSITION: "meters",
    TrackerField.HEAD_ORIENTATION: "normalized",
    TrackerField.GAZE_DIRECTION: "normalized",
}


@dataclass(frozen=True)
class Outlet:
    """One numeric stream: its name and the fields it carries, in channel order."""

    name: str
    fields: tuple[TrackerField, ...]
    outlet: pylsl.StreamOutlet

    def push(self, sample: Values, t: float) -> None:
        values: list[float] = []
        for f in self.fields:
            value = sample.get(f)
            values.extend(value if value is not None else [math.nan] * len(LABELS[f]))
        self.outlet.push_sample(values, t)


@dataclass
class Played:
    """What went out: samples (per stream) and markers, and how late the samples were pushed (s)."""

    streams: list[str]
    samples: int = 0
    markers: int = 0
    push_lag_s: list[float] = field(default_factory=list)


def fields_present(session: SessionFile) -> tuple[TrackerField, ...]:
    return tuple(f for f in TrackerField if any(getattr(fr, f.value) is not None for fr in session.frames))


def numeric_outlet(
    name: str, kind: str, fields: Sequence[TrackerField], session: str, rate_hz: float = FRAME_RATE_HZ
) -> Outlet:
    labels = [label for f in fields for label in LABELS[f]]
    info = pylsl.StreamInfo(name, kind, len(labels), rate_hz, pylsl.cf_double64, name)
    info.set_channel_labels(labels)
    info.set_channel_units([UNITS[f] for f in fields for _ in LABELS[f]])
    info.desc().append_child_value("session", session)
    info.desc().append_child_value("frame", "robot base (m)")
    return Outlet(name, tuple(fields), pylsl.StreamOutlet(info))


def marker_outlet(name: str) -> pylsl.StreamOutlet:
    info = pylsl.StreamInfo(name, MARKERS_TYPE, 1, pylsl.IRREGULAR_RATE, pylsl.cf_string, name)
    info.set_channel_labels(["trial"])
    return pylsl.StreamOutlet(info)


def play(
    path: Path,
    *,
    prefix: str = DEFAULT_PREFIX,
    split: bool = False,
    wait_s: float = 30.0,
    say: Callable[[str], None] = print,
    rate_hz: float = FRAME_RATE_HZ,
) -> Played:
    """Play ``path`` out in real time, its frames as a tracker at ``rate_hz`` sends them
    (``lsl_rate.py``); waits up to ``wait_s`` for every stream to have a consumer."""
    check_rate(rate_hz)
    session = load_session(path)
    present = fields_present(session)
    name = session.frames[0].session if session.frames else path.stem
    if split:
        outlets = [
            numeric_outlet(
                stream_name(prefix, role), kind, [f for f in fields if f in present], name, rate_hz
            )
            for role, (kind, fields) in SPLIT.items()
            if any(f in present for f in fields)
        ]
    else:
        outlets = [numeric_outlet(stream_name(prefix, "tracker"), MOCAP_TYPE, present, name, rate_hz)]
    markers = marker_outlet(stream_name(prefix, "trials"))
    played = Played([o.name for o in outlets] + [stream_name(prefix, "trials")])
    deadline = time.monotonic() + wait_s
    for outlet in [o.outlet for o in outlets] + [markers]:
        if not outlet.wait_for_consumers(max(deadline - time.monotonic(), 0.0)):
            say(f"no consumer of {outlet.get_info().name()} after {wait_s:g} s: playing anyway")
    say(
        f"playing {path} ({len(session.frames)} frames, {len(session.trials)} trials)"
        f" on {', '.join(played.streams)}"
    )
    messages = [e.message for e in session.events]
    items = list(schedule(messages, present, rate_hz))  # before the clock starts: a trial takes ms
    first = next((m.stamp for m in messages if isinstance(m, TrackerFrame)), 0.0)
    origin = pylsl.local_clock() + LEAD_IN_S - first
    last_t = origin + first
    for item in items:
        if isinstance(item, RateSample):
            last_t = origin + item.t
            delay = last_t - pylsl.local_clock()
            if delay > 0:
                time.sleep(delay)
            for outlet in outlets:
                outlet.push(item.values, last_t)
            played.push_lag_s.append(max(pylsl.local_clock() - last_t, 0.0))
            played.samples += 1
        else:
            # a start is stamped with its trial's first frame, an end with its last
            info, upcoming = item
            t = origin + upcoming if info.phase == "start" and upcoming is not None else last_t
            markers.push_sample([marker_text(_marker(info))], t)
            played.markers += 1
    time.sleep(LINGER_S)
    return played


def schedule(
    messages: Sequence[object], fields: Sequence[TrackerField], rate_hz: float
) -> Iterator[RateSample | tuple[TrialInfo, float | None]]:
    """The session's messages in order: each run of frames between two trial messages as samples at
    ``rate_hz``, each trial message with the stamp of the frame after it (None after the last)."""
    run: list[TrackerFrame] = []
    for i, message in enumerate(messages):
        if isinstance(message, TrackerFrame):
            run.append(message)
        elif isinstance(message, TrialInfo):
            yield from _samples(run, fields, rate_hz)
            run = []
            upcoming = next((m.stamp for m in messages[i:] if isinstance(m, TrackerFrame)), None)
            yield message, upcoming
    yield from _samples(run, fields, rate_hz)


def _samples(run: Sequence[TrackerFrame], fields: Sequence[TrackerField], rate_hz: float) -> list[RateSample]:
    if at_session_rate(rate_hz):
        return [RateSample(f.stamp, frame_values(f, fields)) for f in run]
    return resampled(run, fields, rate_hz)


def _marker(info: TrialInfo) -> TrialMarker:
    return TrialMarker(
        phase=info.phase,
        trial=info.trial,
        from_point=info.from_point,
        to_point=info.to_point,
        participant=info.participant,
        source=info.source,
    )

"""A recorded session played out as Lab Streaming Layer streams (``hapticflow lsl-replay``).

What a lab's scene and trackers would publish: the tracker's fields as one numeric stream
(``<prefix>-tracker``, type MoCap) or split as devices publish them (``<prefix>-hand`` and
``<prefix>-head``, MoCap; ``<prefix>-gaze``, Gaze), every channel labelled as ``schemas/lsl.py``
says, and the trials as JSON markers (``<prefix>-trials``, Markers). Each frame is pushed at its
own time on LSL's clock (``local_clock``), the session's spacing kept; an absent field is NaN. A
trial's start marker goes out as soon as the trial before has ended, stamped with its first
frame's time (a marker names when, not when it was sent), its end marker right after its last
frame. LabRecorder records them as any other streams; ``--source lsl`` reads them back.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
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

    def push(self, frame: TrackerFrame, t: float) -> None:
        values: list[float] = []
        for f in self.fields:
            value = getattr(frame, f.value)
            values.extend(value if value is not None else [math.nan] * len(LABELS[f]))
        self.outlet.push_sample(values, t)


@dataclass
class Played:
    """What went out: frames and markers, and how late the frames were pushed (s)."""

    streams: list[str]
    frames: int = 0
    markers: int = 0
    push_lag_s: list[float] = field(default_factory=list)


def fields_present(session: SessionFile) -> tuple[TrackerField, ...]:
    return tuple(f for f in TrackerField if any(getattr(fr, f.value) is not None for fr in session.frames))


def numeric_outlet(name: str, kind: str, fields: Sequence[TrackerField], session: str) -> Outlet:
    labels = [label for f in fields for label in LABELS[f]]
    info = pylsl.StreamInfo(name, kind, len(labels), FRAME_RATE_HZ, pylsl.cf_double64, name)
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
) -> Played:
    """Play ``path`` out in real time; waits up to ``wait_s`` for every stream to have a consumer."""
    session = load_session(path)
    present = fields_present(session)
    name = session.frames[0].session if session.frames else path.stem
    if split:
        outlets = [
            numeric_outlet(stream_name(prefix, role), kind, [f for f in fields if f in present], name)
            for role, (kind, fields) in SPLIT.items()
            if any(f in present for f in fields)
        ]
    else:
        outlets = [numeric_outlet(stream_name(prefix, "tracker"), MOCAP_TYPE, present, name)]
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
    frames = [e.message for e in session.events]
    first = next((m.stamp for m in frames if isinstance(m, TrackerFrame)), 0.0)
    origin = pylsl.local_clock() + LEAD_IN_S - first
    last_t = origin + first
    for i, message in enumerate(frames):
        if isinstance(message, TrackerFrame):
            last_t = origin + message.stamp
            delay = last_t - pylsl.local_clock()
            if delay > 0:
                time.sleep(delay)
            for outlet in outlets:
                outlet.push(message, last_t)
            played.push_lag_s.append(max(pylsl.local_clock() - last_t, 0.0))
            played.frames += 1
        elif isinstance(message, TrialInfo):
            # a start is stamped with its trial's first frame, an end with its last
            upcoming = next((m.stamp for m in frames[i:] if isinstance(m, TrackerFrame)), None)
            t = origin + upcoming if message.phase == "start" and upcoming is not None else last_t
            markers.push_sample([marker_text(_marker(message))], t)
            played.markers += 1
    time.sleep(LINGER_S)
    return played


def _marker(info: TrialInfo) -> TrialMarker:
    return TrialMarker(
        phase=info.phase,
        trial=info.trial,
        from_point=info.from_point,
        to_point=info.to_point,
        participant=info.participant,
        source=info.source,
    )

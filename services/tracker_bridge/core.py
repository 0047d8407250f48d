"""Tracker bridge core: samples and trials in, numbered frames and pacing out. No Zenoh, no bytes.

A recorded session is a sequence of ``SessionEvent``s (trial start, frame, trial end). The
``Replay`` renumbers them for the cell being served (``seq`` strictly increasing across loops,
``stamp`` shifted so session time never runs backwards) and says when each is due.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Protocol

from schemas.lsl import TrialMarker
from schemas.messages import TrackerFrame, TrialInfo
from services.dataio.samples import SessionEvent, TrackerSample

LOOP_GAP_S = 1.0  # session time between the end of one replayed session and the next


@dataclass(frozen=True)
class TrialMark:
    """A live source's trial marker and the time of the frame it goes with: the trial's first
    (start) or last (end), on the source's clock."""

    marker: TrialMarker
    t: float


@dataclass(frozen=True)
class Reading:
    """A live source's reading: a sample, a trial's marker, or a ``ValueError`` with a ``reason``
    for one it could not take (counted, not published), and when it arrived (s,
    ``time.monotonic``'s clock: the kernel's receive time where the source has it, so a stall of
    the bridge does not bunch them)."""

    item: TrackerSample | TrialMark | ValueError
    arrived_s: float


class LiveSource(Protocol):
    """What a real tracker implements (an OpenVR poller, a Unity publisher, LSL streams, ...).

    ``samples`` yields each reading as it arrives, with ``t`` in seconds on a monotonic clock of
    the source; the bridge publishes it as a frame at once. It yields ``None`` when nothing
    arrived for a while (so the bridge can check for shutdown). ``udp.UdpJsonSource`` is one,
    ``lsl.LslSource`` another.
    """

    session_id: str

    def samples(self) -> Iterator[Reading | None]: ...

    def status(self) -> dict[str, int]:
        """The source's own counters (a socket's drops, streams opened), in the bridge's status."""
        ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class Outgoing:
    """One message to publish; ``payload`` is set when the stored bytes can go out unchanged."""

    message: TrackerFrame | TrialInfo
    payload: bytes | None
    due_stamp: float


class Replay:
    """Renumbers recorded sessions for one cell, loop after loop."""

    def __init__(self, cell: str) -> None:
        self.cell = cell
        self.frame_seq = 0
        self.trial_seq = 0
        self.stamp_offset = 0.0
        self.last_stamp: float | None = None
        self.frames_in_trial = 0

    def run(self, events: Sequence[SessionEvent]) -> Iterator[Outgoing]:
        """Outgoing messages of one pass over ``events`` (call again to loop)."""
        if not events:
            return
        first_stamp = min(e.message.stamp for e in events)
        if self.last_stamp is not None:
            self.stamp_offset = self.last_stamp + LOOP_GAP_S - first_stamp
        last_frame_stamp = first_stamp + self.stamp_offset
        for event in events:
            msg = event.message
            stamp = msg.stamp + self.stamp_offset
            if isinstance(msg, TrackerFrame):
                update = {
                    "cell": self.cell,
                    "seq": self.frame_seq,
                    "frame_seq": self.frame_seq,
                    "stamp": stamp,
                }
                self.frame_seq += 1
                self.frames_in_trial += 1
                self.last_stamp = last_frame_stamp = stamp
            else:
                if msg.phase == "start":
                    self.frames_in_trial = 0
                    frame_seq = self.frame_seq
                else:
                    frame_seq = max(self.frame_seq - 1, 0)
                    stamp = last_frame_stamp
                update = {
                    "cell": self.cell,
                    "seq": self.trial_seq,
                    "frame_seq": frame_seq,
                    "stamp": stamp,
                    "frames": self.frames_in_trial if msg.phase == "end" else 0,
                }
                self.trial_seq += 1
            changed = {k: v for k, v in update.items() if getattr(msg, k) != v}
            if changed:
                yield Outgoing(msg.model_copy(update=changed), None, stamp)
            else:
                yield Outgoing(msg, event.payload, stamp)


@dataclass
class Pacer:
    """When a frame with session time ``stamp`` is due on the wall clock, for realtime/speedup."""

    speed: float = 1.0
    _origin_stamp: float | None = None
    _origin_wall: float = 0.0

    def due_wall(self, stamp: float, now_wall: float) -> float:
        if self._origin_stamp is None or stamp < self._origin_stamp:
            self._origin_stamp, self._origin_wall = stamp, now_wall
        return self._origin_wall + (stamp - self._origin_stamp) / self.speed

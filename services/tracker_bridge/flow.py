"""The bridge's bookkeeping, in plain values: which frames the executor acknowledged, how late paced
frames left, a plan's messages grouped into rounds, a live source's trials (its readings:
``live_checks.py``).
No Zenoh, no clock read here."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

from pydantic import ValidationError

from schemas.codec import DecodeError, Rejection
from schemas.lsl import TrialMarker
from schemas.messages import TrialInfo
from services.tracker_bridge.core import Outgoing


@dataclass
class Acks:
    """The newest frame each robot state acknowledged: overall, and per cell (plans)."""

    acked: int = -1
    by_cell: dict[str, int] = field(default_factory=dict)

    def on_state(self, cell: str, frame_seq: int) -> None:
        self.acked = max(self.acked, frame_seq)
        self.by_cell[cell] = max(self.by_cell.get(cell, -1), frame_seq)

    def has(self, frame_seq: int) -> bool:
        return self.acked >= frame_seq

    def cell_has(self, cell: str, frame_seq: int) -> bool:
        return self.by_cell.get(cell, -1) >= frame_seq


@dataclass
class ReplayStats:
    """What the bridge's status reports of a replay."""

    published: int = 0
    loops: int = 0
    ack_timeouts: int = 0
    max_lag_s: float = 0.0  # how late a paced frame left after its due time, worst case
    late_frames: int = 0  # frames that left more than one frame period late

    def frame_sent(self, lag_s: float | None, period_s: float) -> None:
        """One frame out; ``lag_s``: how late it left (None: not paced)."""
        self.published += 1
        if lag_s is not None:
            self.max_lag_s = max(self.max_lag_s, lag_s)
            self.late_frames += lag_s > period_s

    def status(self, elapsed_s: float) -> dict[str, float | int | str]:
        return {
            "frames_published": self.published,
            "loops": self.loops,
            "ack_timeouts": self.ack_timeouts,
            "frames_per_s": round(self.published / elapsed_s, 1) if elapsed_s > 0 else 0.0,
            "max_lag_ms": round(self.max_lag_s * 1e3, 2),
            "late_frames": self.late_frames,
        }


def rounds(interleaved: Iterable[tuple[str, Outgoing]]) -> Iterator[list[tuple[str, Outgoing]]]:
    """A plan's messages in rounds: at most one message per cell each, in order (a round ends
    where its next message is for a cell already in it)."""
    round_: list[tuple[str, Outgoing]] = []
    cells: set[str] = set()
    for cell, out in interleaved:
        if cell in cells:
            yield round_
            round_, cells = [], set()
        round_.append((cell, out))
        cells.add(cell)
    if round_:
        yield round_


@dataclass
class LiveTrials:
    """A live source's trials from its markers: the trial its frames belong to, and each
    marker's ``TrialInfo`` (a start opens a trial, its end closes it with its frame count)."""

    trial: int = 0
    frames: int = 0
    seq: int = 0  # of the trial messages published
    open: bool = False

    def on_frame(self) -> None:
        self.frames += 1

    def on_marker(
        self, marker: TrialMarker, *, cell: str, session: str, next_frame: int, stamp: float
    ) -> list[TrialInfo] | DecodeError:
        """The trial messages of ``marker``, ``next_frame`` the seq the next frame will have: a
        start while a trial is open ends that one first (its end never came); an end that closes
        no open trial of its number, or a marker no ``TrialInfo`` can carry, is an error (counted,
        nothing published)."""
        if marker.phase == "end" and (not self.open or marker.trial != self.trial):
            open_one = f"trial {self.trial} is open" if self.open else "no trial is open"
            return DecodeError(Rejection.OUT_OF_ORDER, f"the end of trial {marker.trial}, but {open_one}")
        out: list[TrialInfo] = []
        try:
            if marker.phase == "start" and self.open:
                out.append(
                    self._info(TrialMarker(phase="end", trial=self.trial), cell, session, next_frame, stamp)
                )
            out.append(self._info(marker, cell, session, next_frame, stamp))
        except ValidationError as exc:
            first = exc.errors()[0]
            return DecodeError(
                Rejection.SCHEMA, f"trial marker {marker.trial}: {first['loc']}: {first['msg']}"
            )
        return out

    def _info(self, marker: TrialMarker, cell: str, session: str, next_frame: int, stamp: float) -> TrialInfo:
        start = marker.phase == "start"
        info = TrialInfo(
            cell=cell,
            seq=self.seq,
            stamp=stamp,
            frame_seq=next_frame if start else max(next_frame - 1, 0),
            phase=marker.phase,
            session=session,
            trial=marker.trial,
            from_point=marker.from_point,
            to_point=marker.to_point,
            participant=marker.participant,
            source=marker.source,
            frames=0 if start else self.frames,
        )
        self.seq += 1
        self.trial, self.open = marker.trial, start
        if start:
            self.frames = 0
        return info

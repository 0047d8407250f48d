"""Recorder core: per cell, what arrived during each trial (counts, seq gaps, rejections).

Plain values in (cell, stream suffix, seq, frame_seq), a summary out when a trial ends.
Messages are attributed to the trial whose frames they descend from (by ``frame_seq``). A
closed trial is summarised once every per-frame stream has answered its last frame (or after a
grace period, so a dead stage cannot hold summaries back).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from schemas.messages import StreamStats, TrialInfo


@dataclass
class _StreamBook:
    messages: int = 0
    first_seq: int | None = None
    last_seq: int | None = None
    gaps: int = 0

    def add(self, seq: int) -> None:
        if self.last_seq is not None and seq > self.last_seq + 1:
            self.gaps += seq - self.last_seq - 1
        if self.first_seq is None:
            self.first_seq = seq
        self.last_seq = seq if self.last_seq is None else max(seq, self.last_seq)
        self.messages += 1

    def stats(self) -> StreamStats:
        return StreamStats(
            messages=self.messages, first_seq=self.first_seq, last_seq=self.last_seq, seq_gaps=self.gaps
        )


@dataclass
class TrialBook:
    start: TrialInfo
    started_wall: float
    streams: dict[str, _StreamBook] = field(default_factory=dict)
    rejected: Counter[str] = field(default_factory=Counter)
    end: TrialInfo | None = None
    end_wall: float | None = None

    def covers(self, frame_seq: int) -> bool:
        return frame_seq >= self.start.frame_seq and (self.end is None or frame_seq <= self.end.frame_seq)


class RecorderCore:
    """Trial bookkeeping for any number of cells."""

    def __init__(self) -> None:
        self.open: dict[str, TrialBook] = {}
        self.closing: dict[str, list[TrialBook]] = {}
        self.answered: dict[str, dict[str, int]] = {}  # cell -> stream -> highest frame_seq seen

    def on_trial(self, info: TrialInfo, wall: float) -> None:
        if info.phase == "start":
            self.open[info.cell] = TrialBook(info, wall)
            return
        book = self.open.pop(info.cell, None)
        if book is None or book.start.trial != info.trial or book.start.session != info.session:
            return  # an end without its start (recorder started mid-trial): nothing to summarise
        book.end, book.end_wall = info, wall
        self.closing.setdefault(info.cell, []).append(book)

    def on_message(self, cell: str, suffix: str, seq: int, frame_seq: int) -> None:
        seen = self.answered.setdefault(cell, {})
        seen[suffix] = max(frame_seq, seen.get(suffix, frame_seq))
        for book in [self.open.get(cell), *self.closing.get(cell, [])]:
            if book is not None and book.covers(frame_seq):
                book.streams.setdefault(suffix, _StreamBook()).add(seq)
                return

    def on_rejected(self, cell: str, reason: str) -> None:
        book = self.open.get(cell)
        if book is not None:
            book.rejected[reason] += 1

    def due(self, cell: str, now_wall: float, grace_s: float, per_frame: tuple[str, ...]) -> list[TrialBook]:
        """Closed trials whose last frame every stream in ``per_frame`` has answered, or past grace."""
        ready: list[TrialBook] = []
        waiting: list[TrialBook] = []
        seen = self.answered.get(cell, {})
        for book in self.closing.get(cell, []):
            assert book.end is not None and book.end_wall is not None
            last = book.end.frame_seq
            answered = all(seen.get(s, -1) >= last for s in per_frame)
            (ready if answered or now_wall - book.end_wall > grace_s else waiting).append(book)
        self.closing[cell] = waiting
        return ready

    @staticmethod
    def summary_fields(book: TrialBook, frame_suffix: str) -> dict[str, Any]:
        assert book.end is not None
        streams = {k: v.stats() for k, v in sorted(book.streams.items())}
        frames = streams[frame_suffix].messages if frame_suffix in streams else 0
        return {
            "session": book.start.session,
            "trial": book.start.trial,
            "from_point": book.start.from_point,
            "to_point": book.start.to_point,
            "frames": frames,
            "frames_announced": book.end.frames,
            "streams": streams,
            "rejected": dict(book.rejected),
            "duration_s": book.end.stamp - book.start.stamp,
        }

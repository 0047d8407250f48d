"""Recorder core: per cell, what arrived during each trial (counts, seq gaps, rejections).

Plain values in (cell, stream suffix, seq, frame_seq and the decoded message), a summary and
the trial's metrics (``metrics.py``) out when a trial ends. Messages are attributed to the trial
whose frames they descend from (by ``frame_seq``). A closed trial is summarised once every
per-frame stream has answered its last frame (or after a grace period, so a dead stage cannot
hold summaries back).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from schemas.messages import (
    ExecutorEvent,
    Message,
    RobotState,
    StreamStats,
    TargetDecision,
    TrackerFrame,
    TrialInfo,
    TrialMetrics,
    Vec3,
)
from services.recorder.latency import HopClock
from services.recorder.metrics import DecisionRecord, EventRecord, StateRecord, TrialTrace, trial_metrics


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
    trace: TrialTrace | None = None
    hops: HopClock = field(default_factory=HopClock)  # matched by frame_seq at the summary

    def __post_init__(self) -> None:
        self.trace = TrialTrace(self.start.stamp, self.start.to_point)

    def add(self, message: Message) -> None:
        """Feed the trial's trace with what the metrics need of ``message``."""
        trace = self.trace
        assert trace is not None
        self.hops.add(message)
        if isinstance(message, TrackerFrame):
            trace.last_hand = message.hand
        elif isinstance(message, TargetDecision):
            trace.decisions.append(
                DecisionRecord(
                    message.stamp,
                    message.point,
                    message.kind,
                    message.rule,
                    message.fallback_reason if message.fallback else None,
                    message.strategy,
                )
            )
        elif isinstance(message, RobotState):
            trace.states.append(
                StateRecord(
                    message.stamp,
                    message.prop_position,
                    message.human_distance_m,
                    message.prop_path_m,
                    message.mode,
                )
            )
        elif isinstance(message, ExecutorEvent):
            trace.events.append(
                EventRecord(
                    message.at_stamp if message.at_stamp is not None else message.stamp,
                    message.event,
                    message.point_from,
                    message.point_to,
                    message.via,
                )
            )

    def metrics(self, interaction: dict[int, Vec3], safe_ids: frozenset[int]) -> TrialMetrics | None:
        trace = self.trace
        assert trace is not None
        if not trace.decisions:
            return None
        trace.latency_s = self.hops.samples()
        return trial_metrics(trace, interaction, safe_ids)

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

    def on_message(
        self, cell: str, suffix: str, seq: int, frame_seq: int, message: Message | None = None
    ) -> None:
        seen = self.answered.setdefault(cell, {})
        seen[suffix] = max(frame_seq, seen.get(suffix, frame_seq))
        for book in [self.open.get(cell), *self.closing.get(cell, [])]:
            if book is not None and book.covers(frame_seq):
                book.streams.setdefault(suffix, _StreamBook()).add(seq)
                if message is not None:
                    book.add(message)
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
        if waiting:
            self.closing[cell] = waiting
        else:
            self.closing.pop(cell, None)  # nothing left to wait for in this cell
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

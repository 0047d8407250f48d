"""Pairing each tracker frame with its prediction (by ``frame_seq``), under a deadline.

Pure: frames, predictions and the clock come in as plain values, frames ready to decide come out,
in frame order per cell. A frame is ready when its prediction is there, when its deadline has
passed (real-time mode: decided on the raw hand, a deadline miss), or at once when no predictor is
alive. A prediction may arrive before its frame (the two come from different publishers): it is
kept until the frame comes. One that arrives after its frame was decided is late and counted.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Generic, Literal, TypeVar

F = TypeVar("F")  # a frame
P = TypeVar("P")  # a prediction
Why = Literal["deadline", "no_predictor"]


@dataclass(frozen=True)
class Ready(Generic[F, P]):
    """A frame to decide now, with its prediction or the reason it has none."""

    cell: str
    frame_seq: int
    frame: F
    prediction: P | None
    missing: Why | None = None


@dataclass
class _Waiting(Generic[F]):
    frame_seq: int
    frame: F
    due: float | None  # None: wait as long as a predictor is alive


class Pairing(Generic[F, P]):
    """Per cell, frames waiting for their predictions, released in order."""

    EARLY_KEPT = 64  # predictions kept per cell whose frames have not come yet

    def __init__(self, deadline_s: float | None) -> None:
        if deadline_s is not None and deadline_s < 0:
            raise ValueError(f"deadline must be ≥ 0 s or None, got {deadline_s}")
        self.deadline_s = deadline_s
        self.predicted_cells: frozenset[str] = frozenset()  # cells a live predictor serves; "*": all
        self.late_predictions = 0
        self._waiting: dict[str, deque[_Waiting[F]]] = {}
        self._early: dict[str, dict[int, P]] = {}
        self._decided_up_to: dict[str, int] = {}

    def frame(self, cell: str, frame_seq: int, frame: F, now: float) -> list[Ready[F, P]]:
        if frame_seq <= self._decided_up_to.get(cell, -1):  # the source restarted: seq 0 again
            self._decided_up_to[cell] = frame_seq - 1
            self._early.pop(cell, None)
        due = None if self.deadline_s is None else now + self.deadline_s
        self._waiting.setdefault(cell, deque()).append(_Waiting(frame_seq, frame, due))
        return self._release(cell, now)

    def prediction(self, cell: str, frame_seq: int, prediction: P, now: float) -> list[Ready[F, P]]:
        if frame_seq <= self._decided_up_to.get(cell, -1):
            self.late_predictions += 1
            return []
        early = self._early.setdefault(cell, {})
        early[frame_seq] = prediction
        while len(early) > self.EARLY_KEPT:  # frames that never came: forget the oldest
            del early[min(early)]
        return self._release(cell, now)

    def tick(self, now: float) -> list[Ready[F, P]]:
        """Frames whose deadline has passed (call often: at least once per frame period)."""
        if self.deadline_s is None:  # nothing expires: frames wait for predictions or liveliness
            return []
        return self._release_all(now)

    def _release_all(self, now: float) -> list[Ready[F, P]]:
        out: list[Ready[F, P]] = []
        for cell in list(self._waiting):
            out += self._release(cell, now)
        return out

    def set_predicted_cells(self, cells: frozenset[str], now: float) -> list[Ready[F, P]]:
        """The cells live predictors serve changed ("*": every cell); a cell none serves does not
        wait any more."""
        self.predicted_cells = cells
        return self._release_all(now)

    def set_predictor_alive(self, alive: bool, now: float) -> list[Ready[F, P]]:
        """One predictor for every cell appeared or went away."""
        return self.set_predicted_cells(frozenset({"*"} if alive else ()), now)

    def predicted(self, cell: str) -> bool:
        return cell in self.predicted_cells or "*" in self.predicted_cells

    def waiting(self) -> int:
        return sum(len(q) for q in self._waiting.values())

    def _release(self, cell: str, now: float) -> list[Ready[F, P]]:
        queue = self._waiting.get(cell)
        early = self._early.get(cell, {})
        out: list[Ready[F, P]] = []
        while queue:
            head = queue[0]
            prediction = early.pop(head.frame_seq, None)
            if prediction is not None:
                ready = Ready(cell, head.frame_seq, head.frame, prediction)
            elif not self.predicted(cell):
                ready = Ready(cell, head.frame_seq, head.frame, None, "no_predictor")
            elif head.due is not None and now >= head.due:
                ready = Ready(cell, head.frame_seq, head.frame, None, "deadline")
            else:
                break
            queue.popleft()
            self._decided_up_to[cell] = head.frame_seq
            out.append(ready)
        if queue is not None and not queue:
            del self._waiting[cell]  # an idle cell costs the deadline tick nothing
        for seq in [s for s in early if s <= self._decided_up_to.get(cell, -1)]:
            del early[seq]  # their frames were decided without them
            self.late_predictions += 1
        return out

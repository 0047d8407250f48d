"""Pairing each tracker frame with its prediction (by ``frame_seq``), under a bounded wait.

Pure: frames, predictions and the clock come in as plain values, frames ready to decide come out,
in frame order per cell. A frame is ready when its prediction is there, when its wait has run out
(a deadline miss), or at once when no predictor is alive for its cell or the cell's predictor is
*silent*. A prediction may arrive before its frame (the two come from different publishers): it is
kept until the frame comes. One that arrives after its frame was decided is late and counted.

No frame waits longer than ``wait_s``, and ``wait_s`` is at most ``HARD_MAX_WAIT_S`` whatever the
caller asks, so nothing a predictor does (a liveliness token with no predictions behind it, a
stall, a flood) holds a decision longer than that. Nor does a frame wait once ``max_behind`` newer
frames of its cell wait behind it: a source that does not wait for the decisions (real time) is
never held up longer than ``max_behind`` frames (16 = 0.47 s at 34 Hz, under the executor's 0.5 s
stale-target hold), while an acked replay, which sends the next frames only as the earlier ones are
answered (``--inflight``, 6 in the evaluation), never has that many waiting; both leave as deadline
misses. So ``deadline_ms = 0`` can wait long for an acked replay's slow predictions without letting a
real-time stream stall. Beyond the bound on each frame:

- **silence**: a cell whose predictor let ``SILENT_AFTER`` frames in a row run out their whole
  wait without a single prediction for the cell arriving meanwhile is *silent*: its frames stop
  waiting (released at once, ``predictor_silent``) until a prediction for the cell is heard again
  (even a late one). A token with nothing behind it costs ``SILENT_AFTER`` waits, not one per
  frame; a predictor that is slow on one frame (its late answer is heard) never trips it.
- **flood**: a prediction more than ``EARLY_AHEAD`` frames ahead of the newest frame of its cell
  answers no frame that can come soon: it is dropped and counted (``unpaired_predictions``), so
  forged far-future ``frame_seq`` cannot push the real early predictions out of the bounded store.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Final, Generic, Literal, TypeVar

from services.selector.core import Fallback

F = TypeVar("F")  # a frame
P = TypeVar("P")  # a prediction
Why = Literal[Fallback.DEADLINE, Fallback.NO_PREDICTOR, Fallback.PREDICTOR_SILENT]

# No frame ever waits longer for its prediction, whatever the settings: Zenoh's liveliness lease (10 s
# by default), within which a frozen predictor's token goes away anyway; the bound is for the rest.
HARD_MAX_WAIT_S: Final = 10.0
SILENT_AFTER: Final = 2  # frames in a row whose whole wait went unanswered: the cell's predictor is silent
MAX_BEHIND: Final = 16  # newer frames of its cell waiting behind a frame: it waits no longer (0.47 s)


@dataclass(frozen=True)
class Ready(Generic[F, P]):
    """A frame to decide now, with its prediction or the reason it has none."""

    cell: str
    frame_seq: int
    frame: F
    prediction: P | None
    missing: Why | None = None
    waited_s: float = 0.0  # from the frame's arrival to its release


@dataclass
class _Waiting(Generic[F]):
    frame_seq: int
    frame: F
    arrived: float
    due: float


class Pairing(Generic[F, P]):
    """Per cell, frames waiting for their predictions, released in order."""

    EARLY_KEPT = 64  # predictions kept per cell whose frames have not come yet
    EARLY_AHEAD = 64  # the farthest ahead of its cell's newest frame a prediction may be kept

    def __init__(self, wait_s: float | None, max_behind: int = MAX_BEHIND) -> None:
        """``wait_s``: the longest a frame waits for its prediction (a real-time deadline); None:
        as long as the hard bound allows (acked replays, where every frame should get its
        prediction). Either way at most ``HARD_MAX_WAIT_S``, and only while fewer than
        ``max_behind`` newer frames of its cell wait behind it."""
        if wait_s is not None and not 0 <= wait_s <= HARD_MAX_WAIT_S:
            raise ValueError(f"wait must be within [0, {HARD_MAX_WAIT_S}] s or None, got {wait_s}")
        if max_behind < 1:
            raise ValueError(f"max_behind must be at least 1, got {max_behind}")
        self.wait_s: float = HARD_MAX_WAIT_S if wait_s is None else wait_s
        self.max_behind = max_behind
        self.predicted_cells: frozenset[str] = frozenset()  # cells a live predictor serves; "*": all
        self.late_predictions = 0
        self.unpaired_predictions = 0  # dropped: too far ahead, or their frame never came
        self.longest_wait_s = 0.0  # of a frame that left with its prediction
        self._waiting: dict[str, deque[_Waiting[F]]] = {}
        self._early: dict[str, dict[int, P]] = {}
        self._decided_up_to: dict[str, int] = {}
        self._newest_frame: dict[str, int] = {}
        self._heard: dict[str, float] = {}  # cell → when a prediction for it last came
        self._unanswered: dict[str, int] = {}  # cell → frames in a row whose wait went unanswered

    def frame(self, cell: str, frame_seq: int, frame: F, now: float) -> list[Ready[F, P]]:
        if frame_seq <= self._decided_up_to.get(cell, -1):  # the source restarted: seq 0 again
            self._decided_up_to[cell] = frame_seq - 1
            self._early.pop(cell, None)
        self._newest_frame[cell] = frame_seq
        self._waiting.setdefault(cell, deque()).append(_Waiting(frame_seq, frame, now, now + self.wait_s))
        return self._release(cell, now)

    def prediction(self, cell: str, frame_seq: int, prediction: P, now: float) -> list[Ready[F, P]]:
        newest = self._newest_frame.get(cell)
        if newest is not None and frame_seq > newest + self.EARLY_AHEAD:
            self.unpaired_predictions += 1
            return []
        self._heard[cell] = now
        self._unanswered.pop(cell, None)  # heard: no longer silent
        if frame_seq <= self._decided_up_to.get(cell, -1):
            self.late_predictions += 1
            return []
        early = self._early.setdefault(cell, {})
        early[frame_seq] = prediction
        while len(early) > self.EARLY_KEPT:  # frames that never came: forget the oldest
            del early[min(early)]
            self.unpaired_predictions += 1
        return self._release(cell, now)

    def tick(self, now: float) -> list[Ready[F, P]]:
        """Frames whose wait has run out (call often: at least once per frame period)."""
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

    def silent(self, cell: str) -> bool:
        """The cell's predictor has a token but answered nothing for ``SILENT_AFTER`` whole waits."""
        return self._unanswered.get(cell, 0) >= SILENT_AFTER

    def silent_cells(self) -> int:
        return sum(n >= SILENT_AFTER for n in self._unanswered.values())

    def forget(self, cell: str, now: float) -> list[Ready[F, P]]:
        """Drop everything kept for ``cell`` (an idle cell a wildcard service lets go); frames
        still waiting leave now, as if no predictor served the cell."""
        out: list[Ready[F, P]] = [
            Ready(cell, w.frame_seq, w.frame, None, Fallback.NO_PREDICTOR, max(now - w.arrived, 0.0))
            for w in self._waiting.pop(cell, deque())
        ]
        for kept in (self._early, self._decided_up_to, self._newest_frame, self._heard, self._unanswered):
            kept.pop(cell, None)
        return out

    def cells(self) -> int:
        """Cells anything is kept for (bounded by the cells served; ``forget`` lets one go)."""
        kept = (
            self._waiting,
            self._early,
            self._decided_up_to,
            self._newest_frame,
            self._heard,
            self._unanswered,
        )
        return len(set().union(*kept))

    def waiting(self) -> int:
        return sum(len(q) for q in self._waiting.values())

    def _release(self, cell: str, now: float) -> list[Ready[F, P]]:
        queue = self._waiting.get(cell)
        early = self._early.get(cell, {})
        out: list[Ready[F, P]] = []
        while queue:
            head = queue[0]
            prediction = early.pop(head.frame_seq, None)
            waited = max(now - head.arrived, 0.0)
            if prediction is not None:
                ready = Ready(cell, head.frame_seq, head.frame, prediction, None, waited)
                self.longest_wait_s = max(self.longest_wait_s, waited)
            elif not self.predicted(cell):
                ready = Ready(cell, head.frame_seq, head.frame, None, Fallback.NO_PREDICTOR, waited)
            elif self.silent(cell):
                ready = Ready(cell, head.frame_seq, head.frame, None, Fallback.PREDICTOR_SILENT, waited)
            elif now >= head.due or len(queue) > self.max_behind:
                ready = Ready(cell, head.frame_seq, head.frame, None, Fallback.DEADLINE, waited)
                if self._heard.get(cell, -float("inf")) < head.arrived:  # its whole wait: nothing
                    self._unanswered[cell] = self._unanswered.get(cell, 0) + 1
            else:
                break
            queue.popleft()
            self._decided_up_to[cell] = head.frame_seq
            out.append(ready)
        if queue is not None and not queue:
            del self._waiting[cell]  # an idle cell costs the tick nothing
        for seq in [s for s in early if s <= self._decided_up_to.get(cell, -1)]:
            del early[seq]  # their frames were decided without them
            self.late_predictions += 1
        return out


def arrived(recv_wall: float, now_monotonic: float, now_wall: float) -> float:
    """When a message received at wall time ``recv_wall`` came, on the monotonic clock: not when this
    thread got to it, so a stall of the selector itself does not turn a prediction that came in time
    into a deadline miss."""
    return now_monotonic - max(0.0, now_wall - recv_wall)

"""Per-hop latency as each message completes a hop (pure), the recorder's hops
(``services/recorder/latency.py``) counted live: tracker→predictor = prediction received − frame
published; predictor→selector = decision published − prediction published; selector→executor =
state's input received − decision published; end to end = state published − frame published.
The two ends of a hop may come in either order (a decision can reach a subscriber before the
prediction it was made from: they travel on different keys). Messages made in one process (a
session through the cores) carry no wall times and complete none.
"""

from __future__ import annotations

from collections import OrderedDict

from schemas.messages import HandPrediction, Message, RobotState, TargetDecision

HOPS = ("tracker_to_predictor", "predictor_to_selector", "selector_to_executor", "end_to_end")
PENDING = 256  # wall times kept per cell and hop end, waiting for the other (seconds at 34 Hz)


class _Hop:
    """One hop between two messages of a frame, matched by ``frame_seq``: the seconds from its
    start to its end once both are seen, whichever came first (bounded: ``PENDING`` each)."""

    def __init__(self) -> None:
        self._starts: OrderedDict[int, float] = OrderedDict()  # frame_seq → wall time, no end yet
        self._ends: OrderedDict[int, float] = OrderedDict()

    def start(self, frame_seq: int, wall: float) -> float | None:
        end = _meet(self._starts, self._ends, frame_seq, wall)
        return None if end is None else end - wall

    def end(self, frame_seq: int, wall: float) -> float | None:
        start = _meet(self._ends, self._starts, frame_seq, wall)
        return None if start is None else wall - start


def _meet(
    mine: OrderedDict[int, float], theirs: OrderedDict[int, float], frame_seq: int, wall: float
) -> float | None:
    """The other end's wall time, if it came first (taken: a hop completes once); else ``wall``
    waits among ``mine``."""
    other = theirs.pop(frame_seq, None)
    if other is None:
        _remember(mine, frame_seq, wall)
    return other


def _remember(book: OrderedDict[int, float], frame_seq: int, wall: float) -> None:
    book[frame_seq] = wall
    while len(book) > PENDING:
        book.popitem(last=False)


class _Book:
    def __init__(self) -> None:
        self.predictor_to_selector = _Hop()
        self.selector_to_executor = _Hop()


class Hops:
    """The hops each message completes, per cell."""

    def __init__(self) -> None:
        self._books: dict[str, _Book] = {}

    def add(self, m: Message) -> list[tuple[str, float]]:
        """``(hop, seconds)`` for each hop ``m`` completes."""
        if not isinstance(m, HandPrediction | TargetDecision | RobotState) or m.pub_wall <= 0:
            return []
        book = self._books.setdefault(m.cell, _Book())
        done: list[tuple[str, float | None]] = []
        if isinstance(m, HandPrediction):
            done.append(("tracker_to_predictor", m.recv_wall - m.frame_wall))
            done.append(("predictor_to_selector", book.predictor_to_selector.start(m.frame_seq, m.pub_wall)))
        elif isinstance(m, TargetDecision):
            done.append(("predictor_to_selector", book.predictor_to_selector.end(m.frame_seq, m.pub_wall)))
            done.append(("selector_to_executor", book.selector_to_executor.start(m.frame_seq, m.pub_wall)))
        else:
            done.append(("selector_to_executor", book.selector_to_executor.end(m.frame_seq, m.recv_wall)))
            done.append(("end_to_end", m.pub_wall - m.frame_wall))
        return [(hop, seconds) for hop, seconds in done if seconds is not None]

    def forget(self, cell: str) -> None:
        self._books.pop(cell, None)

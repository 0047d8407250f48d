"""Per-hop latency as each message completes a hop (pure), the recorder's hops
(``services/recorder/latency.py``) counted live: tracker→predictor = prediction received − frame
published; predictor→selector = decision published − prediction published; selector→executor =
state's input received − decision published; end to end = state published − frame published.
Messages made in one process (a session through the cores) carry no wall times and complete none.
"""

from __future__ import annotations

from collections import OrderedDict

from schemas.messages import HandPrediction, Message, RobotState, TargetDecision

HOPS = ("tracker_to_predictor", "predictor_to_selector", "selector_to_executor", "end_to_end")
PENDING = 256  # publication times kept per cell to pair the next hop with (seconds' worth at 34 Hz)


class _Book:
    def __init__(self) -> None:
        self.prediction_pub: OrderedDict[int, float] = OrderedDict()  # frame_seq → wall time
        self.decision_pub: OrderedDict[int, float] = OrderedDict()


def _remember(book: OrderedDict[int, float], frame_seq: int, wall: float) -> None:
    book[frame_seq] = wall
    while len(book) > PENDING:
        book.popitem(last=False)


class Hops:
    """The hops each message completes, per cell (bounded: ``PENDING`` frames back)."""

    def __init__(self) -> None:
        self._books: dict[str, _Book] = {}

    def add(self, m: Message) -> list[tuple[str, float]]:
        """``(hop, seconds)`` for each hop ``m`` completes."""
        if not isinstance(m, HandPrediction | TargetDecision | RobotState) or m.pub_wall <= 0:
            return []
        book = self._books.setdefault(m.cell, _Book())
        done: list[tuple[str, float]] = []
        if isinstance(m, HandPrediction):
            _remember(book.prediction_pub, m.frame_seq, m.pub_wall)
            done.append(("tracker_to_predictor", m.recv_wall - m.frame_wall))
        elif isinstance(m, TargetDecision):
            _remember(book.decision_pub, m.frame_seq, m.pub_wall)
            if (sent := book.prediction_pub.get(m.frame_seq)) is not None:
                done.append(("predictor_to_selector", m.pub_wall - sent))
        else:
            if (sent := book.decision_pub.get(m.frame_seq)) is not None:
                done.append(("selector_to_executor", m.recv_wall - sent))
            done.append(("end_to_end", m.pub_wall - m.frame_wall))
        return done

    def forget(self, cell: str) -> None:
        self._books.pop(cell, None)

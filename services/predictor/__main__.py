"""Predictor service: one ``HandPrediction`` per tracker frame (``hapticflow serve predictor``).

Serving ``*``, it keeps a window, a model and a publisher per cell for at most ``max_cells`` cells
(the node refuses more, ``cell_limit``); a cell idle for ``idle_cell_s`` is forgotten: its window
and model dropped, its publisher with it (if the cell comes back, a new publisher counts from 0
again, which subscribers see as a new publisher taking the key over).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

from schemas import keys
from schemas.codec import DecodeError, Rejection
from schemas.messages import TrackerFrame
from services.predictor.answers import answer_batch
from services.predictor.settings import PredictorSettings, cell_beliefs, warm_up
from services.runtime import Node, Received
from services.runtime.service import answer_with, serve


def build(node: Node, settings: PredictorSettings) -> Callable[[], None] | None:
    core = settings.core()
    beliefs = cell_beliefs(settings)

    def extra() -> dict[str, float | int | str]:
        faults: dict[str, float | int | str] = {f"faults_{kind}": n for kind, n in core.faults.items()}
        if settings.cell == "*":  # what it holds per cell, bounded by max_cells
            faults.update(tracks=core.tracks())
        return faults

    node.status_extra = extra
    pending: list[tuple[TrackerFrame, Received]] = []

    def forget(cell: str) -> None:  # idle for idle_cell_s (serving "*"): its window and model go
        core.reset(cell)  # (its publisher goes with the cell, see Node.cell_publisher)
        if beliefs is not None:
            beliefs.forget(cell)

    def on_frame(frame: TrackerFrame, received: Received) -> None:
        if received.restarted:
            # the tracker restarted: its frames begin a new window even within the same session
            # and trial (else each would be refused as going back in time until the new stamps
            # passed the old ones)
            predict_pending()
            core.reset(frame.cell)
            node.log.warning("cell %s: frames restarted (a new publisher): window reset", frame.cell)
        pending.append((frame, received))

    def predict_pending() -> None:
        """Every frame that arrived since the last batch, all cells fitted together."""
        if not pending:
            return
        batch = pending[:]
        pending.clear()
        answers = answer_batch(core, beliefs, [f for f, _ in batch], settings.window_s, settings.horizon_s)
        for (frame, received), a in zip(batch, answers, strict=True):
            if a.fields is None:
                node.reject(received.key, DecodeError(Rejection.OUT_OF_ORDER, str(a.error)))
                continue
            answer_with(
                node, keys.PREDICTOR_HAND, frame, received, a.fields.message
            )  # its publisher: per cell

    node.subscribe(keys.TRACKER_FRAME, on_frame)
    node.on_cell_expired(forget)
    return predict_pending


def main(argv: Sequence[str] | None = None) -> None:
    serve("predictor", PredictorSettings, build, argv, prepare=warm_up)


if __name__ == "__main__":
    main(sys.argv[1:])

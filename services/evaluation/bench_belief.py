"""``hapticflow bench belief``: the goal belief's cost per frame, as the predictor pays it.

The predictor updates the beliefs of every frame that arrived since its last batch in one call
(``CellBeliefs.update``). Here each tick of a bundled session's frames is given to N cells at
once, as a tick of N cells arrives, and each batch is timed; the cost per frame is the batch's
time over N. The published ``GoalBelief`` messages are built too (``goals_of``), as published.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from services.dataio.sessions import SESSIONS_DIR, load_session
from services.predictor.answers import goals_of
from services.predictor.core import Prediction
from services.predictor.settings import PredictorSettings, cell_beliefs

DEFAULT_SESSION = SESSIONS_DIR / "synthetic" / "synthetic-p01.mcap"


def bench(
    cells: Sequence[int] = (1, 10, 100), session: Path = DEFAULT_SESSION, ticks: int = 600
) -> dict[str, Any]:
    frames = load_session(session).frames[:ticks]
    beliefs = cell_beliefs(PredictorSettings(goal_belief=True))
    held = Prediction(valid=False, mean=(0.0, 0.0, 0.0), variance=(0.0, 0.0, 0.0), fit_ms=0.0)
    out: dict[str, Any] = {"session": session.name, "ticks": len(frames), "steps": []}
    for n in cells:
        per_frame = []
        for f in frames:
            batch = [(f.model_copy(update={"cell": f"c{i}"}), held) for i in range(n)]
            started = time.perf_counter()
            goals_of(beliefs, batch, 0.3)
            per_frame.append((time.perf_counter() - started) / n)
        us = np.array(per_frame) * 1e6
        out["steps"].append(
            {"cells": n, "median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99))}
        )
    return out


def table(result: dict[str, Any]) -> str:
    lines = ["| cells | per frame, median (µs) | p99 (µs) |", "|---|---|---|"]
    lines += [f"| {s['cells']} | {s['median_us']:.1f} | {s['p99_us']:.1f} |" for s in result["steps"]]
    return "\n".join(lines)

"""Predictor service: one ``HandPrediction`` per tracker frame (``hapticflow serve predictor``).

Serving ``*``, it keeps a window, a model and a publisher per cell for at most ``max_cells`` cells
(the node refuses more, ``cell_limit``); a cell idle for ``idle_cell_s`` is forgotten: its window
and model dropped, its publisher with it (if the cell comes back, a new publisher counts from 0
again, which subscribers see as a new publisher taking the key over).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from schemas import keys
from schemas.codec import DecodeError
from schemas.messages import GoalBelief, HandPrediction, TrackerFrame
from schemas.scene import DEFAULT_SCENE, load_scene
from services.predictor.belief import BeliefParams, CellBeliefs, TrackFrame
from services.predictor.belief import Prediction as BeliefInput
from services.predictor.core import (
    DEFAULT_MODEL,
    InputError,
    Prediction,
    PredictorCore,
    WindowSample,
    make_model,
)
from services.runtime import Node, Received
from services.runtime.lineage import lineage
from services.runtime.service import serve
from services.runtime.settings import ServiceSettings, settings_config


class PredictorSettings(ServiceSettings):
    model_config = settings_config("predictor")
    model: Literal["cgp", "egp", "egp-converged", "basic", "holrd", "cv", "none"] = DEFAULT_MODEL
    window_s: float = Field(default=2.0, gt=0, description="Sliding window, s (paper: 2.0 s = 68 frames).")
    horizon_frac: float = Field(default=0.15, ge=0, le=1, description="Horizon as a fraction of the window.")
    cv_samples: int = Field(default=5, ge=2, description="Samples in the constant-velocity fit.")
    goal_belief: bool = Field(
        default=False,
        description="Publish the goal belief over the scene's points (what STG and STGS read; off by"
        " default: ~14 us a frame, `bench cells` 75 cells with it, 100 without).",
    )
    scene: Path = Field(default=DEFAULT_SCENE, description="The scene whose interaction points it is over.")


def cell_beliefs(settings: PredictorSettings) -> CellBeliefs | None:
    """The goal beliefs the settings ask for (None: no belief published)."""
    if not settings.goal_belief:
        return None
    interaction = load_scene(settings.scene).interaction
    return CellBeliefs([p.id for p in interaction], [p.position for p in interaction], BeliefParams())


def goals_of(
    beliefs: CellBeliefs | None, answered: Sequence[tuple[TrackerFrame, Prediction]], horizon_s: float
) -> list[GoalBelief | None]:
    """Each frame's goal belief after it and its prediction, as published (one batch, in order)."""
    if beliefs is None:
        return [None] * len(answered)
    probabilities = beliefs.update(
        [
            TrackFrame(
                f.cell, (f.session, f.trial), f.stamp, f.hand,
                BeliefInput(p.mean, p.variance, horizon_s, p.valid), f.head_position, f.gaze_direction,
            )
            for f, p in answered
        ]
    )  # fmt: skip
    return [
        GoalBelief(
            points=beliefs.point_ids, probabilities=tuple(row[:-1]), not_reaching=row[-1], origin=origin
        )
        for row, origin in zip(probabilities.tolist(), beliefs.last_origins, strict=True)
    ]


def goal_of(
    beliefs: CellBeliefs | None, frame: TrackerFrame, p: Prediction, horizon_s: float
) -> GoalBelief | None:
    """One frame's goal belief (``goals_of`` for one)."""
    return goals_of(beliefs, [(frame, p)], horizon_s)[0]


def build(node: Node, settings: PredictorSettings) -> Callable[[], None] | None:
    horizon_s = settings.window_s * settings.horizon_frac
    core = PredictorCore(
        lambda: make_model(settings.model, settings.cv_samples), settings.window_s, horizon_s
    )

    def answer(frame: TrackerFrame, received: Received, **fields: Any) -> None:
        pub = node.cell_publisher(keys.PREDICTOR_HAND, frame.cell)  # forgotten with an idle cell
        pub.put(HandPrediction(**lineage(frame, received, pub.next_seq()), **fields))

    def extra() -> dict[str, float | int | str]:
        faults: dict[str, float | int | str] = {f"faults_{kind}": n for kind, n in core.faults.items()}
        if settings.cell == "*":  # what it holds per cell, bounded by max_cells
            faults.update(tracks=core.tracks())
        return faults

    beliefs = cell_beliefs(settings)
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
        samples = [
            WindowSample(f.cell, f.session, f.trial, f.stamp, f.hand, f.hand_velocity) for f, _ in batch
        ]
        predicted = core.step_batch(samples)
        answered = [
            (f, p) for (f, _), p in zip(batch, predicted, strict=True) if not isinstance(p, InputError)
        ]
        goals = iter(goals_of(beliefs, answered, horizon_s))
        for (frame, received), p in zip(batch, predicted, strict=True):
            if isinstance(p, InputError):
                node.reject(received.key, DecodeError("out_of_order", str(p)))
                continue
            answer(
                frame,
                received,
                model=core.model_name,
                valid=p.valid,
                mean=p.mean,
                variance=p.variance,
                window_s=settings.window_s,
                horizon_s=horizon_s,
                fit_ms=p.fit_ms,
                hyperparameters=p.hyperparameters,
                goal=next(goals),
            )

    node.subscribe(keys.TRACKER_FRAME, on_frame)
    node.on_cell_expired(forget)
    return predict_pending


def warm_up(settings: PredictorSettings) -> None:
    """Compile and exercise the model once before the service goes live (numba JIT, caches)."""
    t = np.arange(68) / 34.0
    x = np.column_stack([np.sin(t), np.cos(t), t]) * 0.1
    make_model(settings.model, settings.cv_samples).predict(
        t, x, None, settings.window_s * settings.horizon_frac
    )
    beliefs = cell_beliefs(settings)
    if beliefs is not None:  # the belief's compiled kernel too
        beliefs.update([TrackFrame("warm-up", 0, float(k), tuple(x[k])) for k in range(2)])


def main(argv: Sequence[str] | None = None) -> None:
    serve("predictor", PredictorSettings, build, argv, prepare=warm_up)


if __name__ == "__main__":
    main(sys.argv[1:])

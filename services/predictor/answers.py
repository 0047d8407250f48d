"""What the predictor answers a batch of frames with: each frame's ``HandPrediction`` fields (with
its goal belief) or the input error that refuses it. Plain values in and out; no Zenoh."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from schemas.messages import GoalBelief, TrackerFrame
from services.predictor.belief import CellBeliefs, TrackFrame
from services.predictor.belief import Prediction as BeliefInput
from services.predictor.core import InputError, Prediction, PredictorCore, WindowSample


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


def prediction_fields(
    model: str, p: Prediction, window_s: float, horizon_s: float, goal: GoalBelief | None
) -> dict[str, Any]:
    """A ``HandPrediction``'s fields but its lineage (``runtime.lineage`` adds those)."""
    return {
        "model": model,
        "valid": p.valid,
        "mean": p.mean,
        "variance": p.variance,
        "window_s": window_s,
        "horizon_s": horizon_s,
        "fit_ms": p.fit_ms,
        "hyperparameters": p.hyperparameters,
        "goal": goal,
    }


@dataclass(frozen=True)
class Answer:
    """A frame's prediction fields, or why it has none."""

    frame: TrackerFrame
    fields: dict[str, Any] | None
    error: InputError | None


def answer_batch(
    core: PredictorCore,
    beliefs: CellBeliefs | None,
    frames: Sequence[TrackerFrame],
    window_s: float,
    horizon_s: float,
) -> list[Answer]:
    """Every frame of a batch (all cells fitted together), in order."""
    samples = [WindowSample(f.cell, f.session, f.trial, f.stamp, f.hand, f.hand_velocity) for f in frames]
    predicted = core.step_batch(samples)
    answered = [(f, p) for f, p in zip(frames, predicted, strict=True) if not isinstance(p, InputError)]
    goals = iter(goals_of(beliefs, answered, horizon_s))
    return [
        Answer(f, None, p)
        if isinstance(p, InputError)
        else Answer(f, prediction_fields(core.model_name, p, window_s, horizon_s, next(goals)), None)
        for f, p in zip(frames, predicted, strict=True)
    ]

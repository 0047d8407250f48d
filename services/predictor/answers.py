"""What the predictor answers a batch of frames with: each frame's ``HandPrediction`` fields (with
its goal belief) or the input error that refuses it. Plain values in and out; no Zenoh."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from schemas.messages import GoalBelief, HandPrediction, TrackerFrame, Vec3
from services.predictor.belief import CellBeliefs, TrackFrame
from services.predictor.belief import Prediction as BeliefInput
from services.predictor.core import InputError, Prediction, PredictorCore, WindowSample
from services.runtime.lineage import Lineage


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


@dataclass(frozen=True)
class PredictionFields:
    """A ``HandPrediction`` but its lineage header."""

    model: str
    valid: bool
    mean: Vec3
    variance: Vec3
    window_s: float
    horizon_s: float
    fit_ms: float
    hyperparameters: dict[str, float]
    goal: GoalBelief | None

    def message(self, header: Lineage) -> HandPrediction:
        return HandPrediction(**header, **self.__dict__)


@dataclass(frozen=True)
class Answer:
    """A frame's prediction fields, or why it has none."""

    frame: TrackerFrame
    fields: PredictionFields | None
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
    answers: list[Answer] = []
    for f, p in zip(frames, predicted, strict=True):
        if isinstance(p, InputError):
            answers.append(Answer(f, None, p))
            continue
        fields = PredictionFields(
            core.model_name, p.valid, p.mean, p.variance, window_s, horizon_s, p.fit_ms, p.hyperparameters,
            next(goals),
        )  # fmt: skip
        answers.append(Answer(f, fields, None))
    return answers

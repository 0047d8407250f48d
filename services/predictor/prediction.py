"""What a model answers: the hand's mean and variance at the horizon. Its own module, so that the
core (which picks a model) and the GP models (which make one) both import it, not each other."""

from __future__ import annotations

from dataclasses import dataclass, field

from schemas.messages import Vec3


@dataclass(frozen=True)
class Prediction:
    valid: bool
    mean: Vec3
    variance: Vec3
    fit_ms: float
    hyperparameters: dict[str, float] = field(default_factory=dict)

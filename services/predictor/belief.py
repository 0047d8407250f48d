"""A recursive belief over the scene's interaction points, plus "not reaching" (issue 14, part 1).

Goal inference among known goals as a hidden Markov model, one step per frame:

- **switching**: between two frames the goal changes with rate ``switch_per_s`` (to any state,
  uniformly), so a change of mind is followed within a few frames and no point's probability
  ever reaches 0 or 1;
- **the path** (Dragan & Srinivasa's cost-to-go posterior, made recursive): a goal's likelihood
  grows by ``exp(beta · progress)``, where progress is how much nearer the hand came to it this
  frame; over a straight reach the product telescopes to ``exp(beta · (|x0 − g| − |xt − g|))``;
  "not reaching" has progress ``rest_speed · dt − |Δx|``: a still hand favours it, a moving one not;
- **the prediction**: the GP's predicted hand adds the progress it foresees, per frame
  (scaled by dt / horizon), weighed down by its variance;
- **gaze**: the angle between the gaze ray and the direction from the head to each point, a von
  Mises-like term; it says nothing of reaching or not (rest takes the goals' mean).

Bad inputs (NaN, a frame out of order, no gaze, an invalid prediction) skip their term; the
switching still applies, so missing evidence widens the belief and never breaks it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class BeliefParams:
    beta: float = 60.0  # 1/m: log-likelihood per metre of progress towards a point
    switch_per_s: float = 0.6  # rate of a change of mind (any state to any other)
    rest_speed_m_s: float = 0.1  # a hand slower than about half this is "not reaching"
    # 1/m, for the progress the prediction foresees: 0, as intent-eval measured best (10, 30 worse)
    beta_prediction: float = 0.0
    prediction_sigma_m: float = 0.05  # a prediction this uncertain (per axis) counts half
    gaze_kappa_rad: float = 0.2  # the gaze ray's angular spread around its target
    gaze_weight: float = 0.3  # per frame: gaze is a hint, not a measurement
    near_sigma_m: float = 0.05  # a hand at rest this far from a point is as likely there as not
    near_weight: float = 0.2  # per frame
    near_tau_s: float = 0.5  # a moving hand's reach of the nearness term grows by speed x this
    smoothing: float = 0.3  # of the hand's speed (an exponential average per frame)
    floor: float = 1e-9  # no state's probability falls below this


@dataclass(frozen=True)
class Prediction:
    """What the belief reads of a hand prediction."""

    mean: tuple[float, float, float]
    variance: tuple[float, float, float]
    horizon_s: float
    valid: bool = True


def _finite(values: Sequence[float] | None) -> bool:
    return values is not None and all(math.isfinite(v) for v in values)


class GoalBelief:
    """P(goal) for each point in ``points`` and, last, "not reaching"; ``update`` once per frame."""

    def __init__(self, points: Sequence[Sequence[float]], params: BeliefParams | None = None) -> None:
        self.params = params or BeliefParams()
        self.points: Array = np.asarray(points, dtype=float).reshape(-1, 3)
        self.states = len(self.points) + 1
        self.reset()

    def reset(self) -> None:
        self.probabilities: Array = np.full(self.states, 1.0 / self.states)
        self._hand: Array | None = None
        self._stamp: float | None = None
        self._velocity: Array = np.zeros(3)
        self._origin: int | None = None  # the point the hand last rested at
        self._peak = 0.0  # the hand's top speed since it last rested

    @property
    def rest(self) -> float:
        return float(self.probabilities[-1])

    def _switch(self, dt: float) -> None:
        eps = 1.0 - math.exp(-self.params.switch_per_s * dt)
        self.probabilities = (1.0 - eps) * self.probabilities + eps / self.states

    def update(
        self,
        stamp: float,
        hand: Sequence[float],
        prediction: Prediction | None = None,
        head: Sequence[float] | None = None,
        gaze: Sequence[float] | None = None,
    ) -> Array:
        p = self.params
        if not (math.isfinite(stamp) and _finite(hand)):
            return self.probabilities  # nothing to learn from: unchanged
        x = np.asarray(hand, dtype=float)
        if self._stamp is None or self._hand is None or stamp <= self._stamp:
            if self._stamp is not None and stamp <= self._stamp:
                return self.probabilities  # out of order or repeated: ignored
            self._stamp, self._hand = stamp, x
            return self.probabilities
        dt = min(stamp - self._stamp, 1.0)  # a long gap is one long switch, not more
        self._switch(dt)
        log_l = np.zeros(self.states)
        to_points = np.linalg.norm(self.points - x, axis=1)
        progress = np.linalg.norm(self.points - self._hand, axis=1) - to_points
        log_l[:-1] += p.beta * progress
        velocity = (x - self._hand) / max(dt, 1e-3)
        self._velocity += p.smoothing * (velocity - self._velocity)
        speed = float(np.linalg.norm(self._velocity))
        log_l[-1] += p.beta * dt * (p.rest_speed_m_s - speed)
        resting = speed < p.rest_speed_m_s
        self._peak = speed if resting else max(self._peak, speed)
        nearest = int(np.argmin(to_points))
        if resting and to_points[nearest] < 2 * p.near_sigma_m:
            self._origin = nearest
        if p.near_weight > 0:
            # a hand slowing down stops within about speed x near_tau: near a point, it is at it
            # or about to be; one speeding up says nothing of where it stops
            slowing = 1.0 if resting else 1.0 - speed / self._peak
            sigma = p.near_sigma_m + speed * p.near_tau_s
            near = -0.5 * (to_points / sigma) ** 2
            log_l[:-1] += p.near_weight * slowing * near
            log_l[-1] += p.near_weight * slowing * float(near.max())  # at rest by a point: either
        if (
            prediction is not None
            and prediction.valid
            and _finite(prediction.mean)
            and _finite(prediction.variance)
            and prediction.horizon_s > 0
        ):
            mean = np.asarray(prediction.mean, dtype=float)
            spread = float(np.sum(np.maximum(prediction.variance, 0.0)))
            weight = 1.0 / (1.0 + spread / (3 * p.prediction_sigma_m**2))
            scale = p.beta_prediction * weight * min(dt / prediction.horizon_s, 1.0)
            foreseen = to_points - np.linalg.norm(self.points - mean, axis=1)
            log_l[:-1] += scale * foreseen
            log_l[-1] += scale * (p.rest_speed_m_s * prediction.horizon_s - float(np.linalg.norm(mean - x)))
        if _finite(head) and _finite(gaze):
            direction = np.asarray(gaze, dtype=float)
            norm = float(np.linalg.norm(direction))
            if norm > 1e-9:
                rays = self.points - np.asarray(head, dtype=float)
                cos = rays @ (direction / norm) / np.maximum(np.linalg.norm(rays, axis=1), 1e-9)
                angle = np.arccos(np.clip(cos, -1.0, 1.0))
                looked_at = int(np.argmin(angle))
                # eyes on the point the hand rests at, or last rested at, watch where it comes
                # from, not where it goes (they stay there until the saccade to the goal)
                if looked_at != self._origin:
                    gaze_l = -0.5 * (angle / p.gaze_kappa_rad) ** 2
                    log_l[:-1] += p.gaze_weight * gaze_l
                    log_l[-1] += p.gaze_weight * float(np.mean(gaze_l))
        posterior = np.log(self.probabilities) + log_l
        posterior = np.exp(posterior - posterior.max())
        posterior /= posterior.sum()
        posterior = np.maximum(posterior, p.floor)
        self.probabilities = posterior / posterior.sum()
        self._stamp, self._hand = stamp, x
        return self.probabilities

    def most_probable(self) -> int | None:
        """Index into ``points`` of the most probable goal, None while "not reaching" leads."""
        best = int(np.argmax(self.probabilities))
        return None if best == self.states - 1 else best


class CellBeliefs:
    """A ``GoalBelief`` per cell, begun anew with each trial (a session and trial not seen last)."""

    def __init__(
        self, point_ids: Sequence[int], points: Sequence[Sequence[float]], params: BeliefParams
    ) -> None:
        self.point_ids = tuple(point_ids)
        self._points = [tuple(p) for p in points]
        self._params = params
        self._cells: dict[str, tuple[tuple[str, int], GoalBelief]] = {}

    def update(
        self,
        cell: str,
        trial: tuple[str, int],
        stamp: float,
        hand: Sequence[float],
        prediction: Prediction | None,
        head: Sequence[float] | None,
        gaze: Sequence[float] | None,
    ) -> Array:
        held = self._cells.get(cell)
        if held is None or held[0] != trial:
            held = (trial, GoalBelief(self._points, self._params))
            self._cells[cell] = held
        return held[1].update(stamp, hand, prediction, head, gaze)

    def forget(self, cell: str) -> None:
        self._cells.pop(cell, None)

    def __len__(self) -> int:
        return len(self._cells)

"""A recursive belief over the scene's interaction points, plus "not reaching" (issue 14, part 1).

Goal inference among known goals as a hidden Markov model, one step per frame:

- **switching**: between two frames the goal changes with rate ``switch_per_s`` (to any state,
  uniformly), so a change of mind is followed within a few frames and no point's probability
  ever reaches 0 or 1;
- **the path** (Dragan & Srinivasa's cost-to-go posterior, made recursive): a goal's likelihood
  grows by ``exp(beta · progress)``, where progress is how much nearer the hand came to it this
  frame; over a straight reach the product telescopes to ``exp(beta · (|x0 − g| − |xt − g|))``;
  "not reaching" gains ``beta · dt · (rest_speed − speed)``, the speed smoothed over frames;
- **nearness**: a hand slowing down or at rest is at the point near it or about to be:
  ``−½ (d / σ)²`` with σ = ``near_sigma`` + speed · ``near_tau``, weighed by how far the hand is
  below its top speed since it last rested (one speeding up says nothing of where it stops, and
  would favour the points on its way); "not reaching" ties with the nearest point;
- **the prediction**: the GP's predicted hand adds the progress it foresees, per frame
  (scaled by dt / horizon), weighed down by its variance (weight 0 by default: measured worse);
- **gaze**: the angle between the gaze ray and the direction from the head to each point, a von
  Mises-like term, except while the eyes are on the point the hand rests at or last rested at —
  they stay there until the saccade to the goal, watching where the hand comes from.

Bad inputs (NaN, a frame out of order, no gaze, an invalid prediction) skip their term; the
switching still applies, so missing evidence widens the belief and never breaks it.

``Beliefs`` holds many tracks (one row each) and updates a batch of them in one pass of numpy:
a predictor serving a hundred cells pays for the arithmetic once per tick, not per frame.
``GoalBelief`` is one track of it.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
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
    smoothing: float = 0.3  # of the hand's velocity (an exponential average per frame)
    floor: float = 1e-9  # no state's probability falls below this
    max_accel_m_s2: float = 40.0  # a frame implying more is a tracker jump (a reach peaks ~15)


@dataclass(frozen=True)
class Prediction:
    """What the belief reads of a hand prediction."""

    mean: tuple[float, float, float]
    variance: tuple[float, float, float]
    horizon_s: float
    valid: bool = True


NAN3 = (math.nan, math.nan, math.nan)


def _norm(a: Array) -> Array:
    """Euclidean norm over the last axis (np.linalg.norm's checks cost more than the sum here)."""
    return np.sqrt(np.einsum("...i,...i->...", a, a))


def _rows(values: Sequence[Sequence[float] | None]) -> Array:
    """(n, 3), NaN where a value is missing or not three numbers."""
    try:
        return np.array([NAN3 if v is None else v for v in values], dtype=float).reshape(len(values), 3)
    except (ValueError, TypeError):  # ragged or not numbers: row by row
        out = np.full((len(values), 3), np.nan)
        for i, v in enumerate(values):
            if v is not None and len(v) == 3:
                out[i] = v
        return out


@dataclass(frozen=True)
class Frames:
    """A batch of frames, one per track, as arrays (NaN where a value is missing)."""

    rows: npt.NDArray[np.int64]
    stamps: Array
    hands: Array  # (n, 3)
    heads: Array
    gazes: Array
    means: Array  # the prediction's; NaN where there is none or it is not valid
    variances: Array
    horizons: Array

    @classmethod
    def of(
        cls,
        rows: Sequence[int],
        stamps: Sequence[float],
        hands: Sequence[Sequence[float] | None],
        predictions: Sequence[Prediction | None],
        heads: Sequence[Sequence[float] | None],
        gazes: Sequence[Sequence[float] | None],
    ) -> Frames:
        used = [q if q is not None and q.valid else None for q in predictions]
        return cls(
            np.array(rows, dtype=np.int64),
            np.array(stamps, dtype=float),
            _rows(hands),
            _rows(heads),
            _rows(gazes),
            _rows([q.mean if q is not None else None for q in used]),
            _rows([q.variance if q is not None else None for q in used]),
            np.array([q.horizon_s if q is not None else math.nan for q in used], dtype=float),
        )

    def take(self, index: npt.NDArray[np.int64] | npt.NDArray[np.bool_]) -> Frames:
        return Frames(*(getattr(self, f)[index] for f in self.__dataclass_fields__))


class Beliefs:
    """Goal beliefs of many tracks over the same points: row r is one track's state."""

    def __init__(self, points: Sequence[Sequence[float]], params: BeliefParams | None = None) -> None:
        self.params = params or BeliefParams()
        self.points: Array = np.asarray(points, dtype=float).reshape(-1, 3)
        self.states = len(self.points) + 1
        self.probabilities: Array = np.zeros((0, self.states))
        self._stamp: Array = np.zeros(0)  # NaN: no frame yet
        self._hand: Array = np.zeros((0, 3))
        self._velocity: Array = np.zeros((0, 3))
        self._peak: Array = np.zeros(0)  # top speed since the hand last rested
        self._origin = np.zeros(0, dtype=np.int64)  # the point it last rested at; -1: none
        self._raw: Array = np.zeros((0, 3))  # the last accepted frame's own velocity
        self._size = 0

    def __len__(self) -> int:
        return self._size

    def add(self) -> int:
        """A new track, uniform; its row."""
        row = self._size
        grow = max(16, row)
        if row == len(self._stamp):  # amortised: capacity doubles
            self.probabilities = np.vstack([self.probabilities, np.zeros((grow, self.states))])
            self._stamp = np.concatenate([self._stamp, np.zeros(grow)])
            self._hand = np.vstack([self._hand, np.zeros((grow, 3))])
            self._velocity = np.vstack([self._velocity, np.zeros((grow, 3))])
            self._peak = np.concatenate([self._peak, np.zeros(grow)])
            self._origin = np.concatenate([self._origin, np.zeros(grow, dtype=np.int64)])
            self._raw = np.vstack([self._raw, np.zeros((grow, 3))])
        self._size = row + 1
        self.reset(row)
        return row

    def reset(self, row: int) -> None:
        self.probabilities[row] = 1.0 / self.states
        self._stamp[row] = math.nan
        self._hand[row] = 0.0
        self._velocity[row] = 0.0
        self._peak[row] = 0.0
        self._origin[row] = -1
        self._raw[row] = 0.0

    def update(self, frames: Frames) -> Array:
        """One frame for each track in ``frames`` (each row at most once); their beliefs, (n, S)."""
        rows = frames.rows
        if len(np.unique(rows)) != len(rows):
            raise ValueError("a batch updates each track at most once")
        ok = np.isfinite(frames.stamps) & np.isfinite(frames.hands).all(axis=1)  # else nothing to learn
        first = ok & np.isnan(self._stamp[rows])
        self._stamp[rows[first]], self._hand[rows[first]] = frames.stamps[first], frames.hands[first]
        step = ok & ~first & (frames.stamps > self._stamp[rows])  # out of order or repeated: ignored
        if step.any():
            self._step(frames.take(step))
        return self.probabilities[rows].copy()

    def _step(self, frames: Frames) -> None:
        p = self.params
        rows = frames.rows
        dt = frames.stamps - self._stamp[rows]
        raw = (frames.hands - self._hand[rows]) / np.maximum(dt, 1e-3)[:, None]
        # a tracker glitch: a frame whose own velocity changes faster than a hand can accelerate
        # (a marker swap, a reflection: real trackers jump ~9 cm for one frame and back) is no
        # evidence; the bound grows with the time since the last frame taken, so a hand that
        # stays where it jumped to is taken there within a few frames (0.5 m: 4)
        jump = _norm(raw - self._raw[rows]) > p.max_accel_m_s2 * np.maximum(dt, 1 / 34)
        if (~jump).any():
            self._evidence(frames.take(~jump), raw[~jump])

    def _evidence(self, frames: Frames, raw: Array) -> None:
        p, k = self.params, len(self.points)
        rows, stamps, x = frames.rows, frames.stamps, frames.hands
        dt = np.minimum(stamps - self._stamp[rows], 1.0)  # a long gap is one long switch, not more
        eps = (1.0 - np.exp(-p.switch_per_s * dt))[:, None]
        prior = (1.0 - eps) * self.probabilities[rows] + eps / self.states
        log_l = np.zeros((len(rows), self.states))
        to_points = _norm(self.points[None] - x[:, None])  # (n, k)
        before = _norm(self.points[None] - self._hand[rows][:, None])
        log_l[:, :k] += p.beta * (before - to_points)
        velocity = self._velocity[rows] + p.smoothing * (
            (x - self._hand[rows]) / np.maximum(dt, 1e-3)[:, None] - self._velocity[rows]
        )
        speed = _norm(velocity)
        log_l[:, k] += p.beta * dt * (p.rest_speed_m_s - speed)
        resting = speed < p.rest_speed_m_s
        peak = np.where(resting, speed, np.maximum(self._peak[rows], speed))
        nearest = np.argmin(to_points, axis=1)
        at_point = resting & (to_points[np.arange(len(rows)), nearest] < 2 * p.near_sigma_m)
        origin = np.where(at_point, nearest, self._origin[rows])
        if p.near_weight > 0:
            slowing = np.where(resting, 1.0, 1.0 - speed / np.maximum(peak, 1e-9))
            sigma = p.near_sigma_m + speed * p.near_tau_s
            near = -0.5 * (to_points / sigma[:, None]) ** 2
            weight = (p.near_weight * slowing)[:, None]
            log_l[:, :k] += weight * near
            log_l[:, k] += weight[:, 0] * near.max(axis=1)  # at rest by a point: either
        if p.beta_prediction > 0:
            log_l += self._prediction_terms(frames, to_points, dt)
        if p.gaze_weight > 0:
            log_l += self._gaze_terms(frames, origin)
        posterior = np.log(prior) + log_l
        posterior = np.exp(posterior - posterior.max(axis=1, keepdims=True))
        posterior /= posterior.sum(axis=1, keepdims=True)
        posterior = np.maximum(posterior, p.floor)
        self.probabilities[rows] = posterior / posterior.sum(axis=1, keepdims=True)
        self._stamp[rows], self._hand[rows], self._velocity[rows] = stamps, x, velocity
        self._peak[rows], self._origin[rows], self._raw[rows] = peak, origin, raw

    def _prediction_terms(self, frames: Frames, to_points: Array, dt: Array) -> Array:
        p, k = self.params, len(self.points)
        x, mean, variance, horizon = frames.hands, frames.means, frames.variances, frames.horizons
        valid = np.ones(len(x), dtype=bool)  # an invalid prediction's values are NaN
        usable = valid & np.isfinite(mean).all(1) & np.isfinite(variance).all(1) & (horizon > 0)
        out = np.zeros((len(x), self.states))
        if not usable.any():
            return out
        spread = np.sum(np.maximum(np.nan_to_num(variance), 0.0), axis=1)
        weight = 1.0 / (1.0 + spread / (3 * p.prediction_sigma_m**2))
        horizon = np.where(usable, horizon, 1.0)
        scale = np.where(usable, p.beta_prediction * weight * np.minimum(dt / horizon, 1.0), 0.0)
        mean = np.where(usable[:, None], mean, x)
        foreseen = to_points - _norm(self.points[None] - mean[:, None])
        out[:, :k] = scale[:, None] * foreseen
        out[:, k] = scale * (p.rest_speed_m_s * horizon - _norm(mean - x))
        return out

    def _gaze_terms(self, frames: Frames, origin: npt.NDArray[np.int64]) -> Array:
        p, k = self.params, len(self.points)
        head, gaze = frames.heads, frames.gazes
        norm = _norm(gaze)
        usable = np.isfinite(head).all(1) & np.isfinite(gaze).all(1) & (norm > 1e-9)
        out = np.zeros((len(head), self.states))
        if not usable.any():
            return out
        direction = np.where(usable[:, None], gaze, 1.0) / np.where(usable, norm, np.sqrt(3))[:, None]
        rays = self.points[None] - np.where(usable[:, None], head, 0.0)[:, None]
        cos = np.einsum("nkc,nc->nk", rays, direction) / np.maximum(_norm(rays), 1e-9)
        angle = np.arccos(np.clip(cos, -1.0, 1.0))
        informative = usable & (np.argmin(angle, axis=1) != origin)
        gaze_l = np.where(informative[:, None], -0.5 * (angle / p.gaze_kappa_rad) ** 2, 0.0)
        out[:, :k] = p.gaze_weight * gaze_l
        out[:, k] = p.gaze_weight * gaze_l.mean(axis=1)
        return out


class GoalBelief:
    """One track: P(goal) for each point in ``points`` and, last, "not reaching"."""

    def __init__(self, points: Sequence[Sequence[float]], params: BeliefParams | None = None) -> None:
        self._beliefs = Beliefs(points, params)
        self._row = self._beliefs.add()
        self.points = self._beliefs.points
        self.states = self._beliefs.states

    @property
    def probabilities(self) -> Array:
        return self._beliefs.probabilities[self._row].copy()

    @property
    def rest(self) -> float:
        return float(self._beliefs.probabilities[self._row, -1])

    def reset(self) -> None:
        self._beliefs.reset(self._row)

    def update(
        self,
        stamp: float,
        hand: Sequence[float],
        prediction: Prediction | None = None,
        head: Sequence[float] | None = None,
        gaze: Sequence[float] | None = None,
    ) -> Array:
        return self._beliefs.update(Frames.of([self._row], [stamp], [hand], [prediction], [head], [gaze]))[0]

    def most_probable(self) -> int | None:
        """Index into ``points`` of the most probable goal, None while "not reaching" leads."""
        best = int(np.argmax(self.probabilities))
        return None if best == self.states - 1 else best


@dataclass(frozen=True)
class TrackFrame:
    """One frame of a track that ``CellBeliefs`` keeps by cell and trial."""

    cell: str
    trial: Hashable  # a new value begins the cell's belief anew
    stamp: float
    hand: Sequence[float]
    prediction: Prediction | None = None
    head: Sequence[float] | None = None
    gaze: Sequence[float] | None = None


class CellBeliefs:
    """A belief per cell, begun anew with each trial; a batch of frames updated together."""

    def __init__(
        self, point_ids: Sequence[int], points: Sequence[Sequence[float]], params: BeliefParams
    ) -> None:
        self.point_ids = tuple(point_ids)
        self._beliefs = Beliefs(points, params)
        self._cells: dict[str, tuple[Hashable, int]] = {}
        self._free: list[int] = []

    def _row(self, cell: str, trial: Hashable) -> int:
        held = self._cells.get(cell)
        if held is not None and held[0] == trial:
            return held[1]
        if held is not None:
            row = held[1]
            self._beliefs.reset(row)
        else:
            row = self._free.pop() if self._free else self._beliefs.add()
            self._beliefs.reset(row)
        self._cells[cell] = (trial, row)
        return row

    def update(self, frames: Sequence[TrackFrame]) -> Array:
        """Each frame's belief after it, in order (a cell's frames in the batch taken in turn)."""
        rows = [self._row(f.cell, f.trial) for f in frames]
        batch = Frames.of(
            rows,
            [f.stamp for f in frames],
            [f.hand for f in frames],
            [f.prediction for f in frames],
            [f.head for f in frames],
            [f.gaze for f in frames],
        )
        if len(set(rows)) == len(rows):
            return self._beliefs.update(batch)
        out = np.zeros((len(frames), self._beliefs.states))
        pending = np.arange(len(frames))
        while len(pending):  # rounds: each cell at most once per round, in its frames' order
            _, first = np.unique(batch.rows[pending], return_index=True)
            this = pending[np.sort(first)]
            out[this] = self._beliefs.update(batch.take(this))
            pending = np.setdiff1d(pending, this, assume_unique=True)
        return out

    def forget(self, cell: str) -> None:
        held = self._cells.pop(cell, None)
        if held is not None:
            self._free.append(held[1])

    def __len__(self) -> int:
        return len(self._cells)

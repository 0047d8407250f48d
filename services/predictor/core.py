"""Predictor core: a sliding window of the hand per cell and a model that extrapolates it.

Plain values in (time, hand, optional tracker velocity), a ``Prediction`` out; no Zenoh. The
window is kept in session time, so a dropped tracker frame leaves a gap in time instead of
shifting the horizon. Baselines here: ``none`` (hold the last sample) and ``cv`` (constant
velocity by least squares over the last few samples); the GP models (``gp/``) share the interface.

Tracker faults lower the confidence of every model alike (the models themselves see only a
window of samples, and a gap in it does not widen their posterior: measured, the variance after a
1 s dropout was lower than before it, and a frozen tracker drove it to ~1e-7 m²). The core flags:

- a **gap**: the newest sample more than ``gap_s`` (0.1 s, three missed frames at 34 Hz) after the
  one before;
- a **jump**: the hand more than ``jump_m`` (0.2 m, ~7 m/s at 34 Hz; reaches peak at ~1.8 m/s)
  from the sample before;
- a **freeze**: ``freeze_frames`` (5) or more identical positions in a row (a live tracker's noise
  never repeats a position; the bundled sessions repeat one at most 3 times).

From a fault until ``recover_frames`` (10 = 0.3 s) samples have followed it, predictions are
``valid = False`` (the selector then decides without them, reason ``prediction_not_valid``) and
their variance is at least (``unknown_speed_m_s`` · (unobserved time + horizon) + jump)² per axis:
what a hand moving at up to 2 m/s could have done unseen. The mean stays the model's. Faults are
counted per kind in ``faults`` (the predictor's status ``extra``).
"""

from __future__ import annotations

import math
import time
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, Protocol

import numpy as np

from schemas.codec import Rejection
from schemas.messages import Vec3
from services.predictor.prediction import Prediction


class InputError(ValueError):
    """An input the core refuses; ``reason`` is counted by the adapter."""

    def __init__(self, reason: Rejection, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


class Model(Protocol):
    name: str

    def predict(self, t: np.ndarray, x: np.ndarray, v: np.ndarray | None, horizon_s: float) -> Prediction: ...


def _vec(a: np.ndarray) -> Vec3:
    return (float(a[0]), float(a[1]), float(a[2]))


class HoldModel:
    """``none``: the hand stays where it is."""

    name = "none"

    def predict(self, t: np.ndarray, x: np.ndarray, v: np.ndarray | None, horizon_s: float) -> Prediction:
        return Prediction(True, _vec(x[-1]), (0.0, 0.0, 0.0), 0.0)


class ConstantVelocityModel:
    """``cv``: velocity from a least-squares line over the last ``samples`` points, per axis."""

    name = "cv"

    def __init__(self, samples: int = 5) -> None:
        if samples < 2:
            raise ValueError(f"cv needs at least 2 samples, got {samples}")
        self.samples = samples

    def predict(self, t: np.ndarray, x: np.ndarray, v: np.ndarray | None, horizon_s: float) -> Prediction:
        if len(t) < 2:
            return Prediction(False, _vec(x[-1]), (0.0, 0.0, 0.0), 0.0)
        tt, xx = t[-self.samples :], x[-self.samples :]
        dt = tt - tt[-1]
        design = np.column_stack([np.ones_like(dt), dt])
        coef, *_ = np.linalg.lstsq(design, xx, rcond=None)  # rows: position at t_last, velocity
        mean = coef[0] + coef[1] * horizon_s
        resid = xx - design @ coef
        dof = max(len(tt) - 2, 1)
        noise = (resid**2).sum(axis=0) / dof
        spread = float(((dt - dt.mean()) ** 2).sum()) or 1.0
        # variance of intercept + h·slope for an ordinary least-squares line
        var = noise * (1.0 / len(tt) + (horizon_s - dt.mean()) ** 2 / spread)
        return Prediction(
            True,
            _vec(mean),
            _vec(var),
            0.0,
            {"vx": float(coef[1, 0]), "vy": float(coef[1, 1]), "vz": float(coef[1, 2])},
        )


MODELS = ("cgp", "egp", "egp-converged", "basic", "holrd", "cv", "none")
DEFAULT_MODEL: Final = "cgp"


def make_model(name: str, cv_samples: int = 5) -> Model:
    """A fresh model (each cell gets its own: GP models keep warm-start state)."""
    if name == "none":
        return HoldModel()
    if name == "cv":
        return ConstantVelocityModel(cv_samples)
    if name in MODELS:
        from services.predictor.gp import models

        gp_models: dict[str, Callable[[], Model]] = {
            "cgp": models.CenteredGP,
            "egp": models.EnhancedGP,
            "egp-converged": lambda: models.EnhancedGP(models.CONVERGED),  # the reference of the checks
            "basic": models.BasicGP,
            "holrd": models.HodlrGP,
        }
        return gp_models[name]()
    raise ValueError(f"unknown predictor model {name!r}; known: {', '.join(MODELS)}")


@dataclass(frozen=True)
class WindowSample:
    """One tracker frame as the predictor needs it."""

    cell: str
    session: str
    trial: int
    t: float
    hand: Vec3
    velocity: Vec3 | None


class _Track:
    """A cell's sliding window in preallocated arrays: appending and trimming copy nothing, and
    the window handed to a model is a view (no per-frame list → array conversion)."""

    def __init__(self, key: tuple[str, int], model: Model, capacity: int = 256) -> None:
        self.key = key
        self.model = model
        self._t = np.empty(capacity)
        self._x = np.empty((capacity, 3))
        self._v = np.empty((capacity, 3))
        self._has_v = np.zeros(capacity, dtype=bool)
        self.head = self.tail = 0
        self._without_v = 0  # samples in the window that came without a tracker velocity
        self.since_fault = 1 << 30  # samples since the last gap, jump or freeze
        self.fault_sigma = 0.0  # the last fault's standard deviation floor, m
        self.identical = 0  # samples in a row equal to the one before

    @property
    def t(self) -> np.ndarray:
        return self._t[self.head : self.tail]

    @property
    def x(self) -> np.ndarray:
        return self._x[self.head : self.tail]

    def velocities(self) -> np.ndarray | None:
        return self._v[self.head : self.tail] if self._without_v == 0 else None

    def append(self, t: float, hand: Vec3, velocity: Vec3 | None) -> None:
        if self.tail == len(self._t):  # full: move the window to the front, or grow
            n = self.tail - self.head
            if n > len(self._t) // 2:
                self._grow()
            for arr in (self._t, self._x, self._v, self._has_v):
                arr[:n] = arr[self.head : self.tail]
            self.head, self.tail = 0, n
        i = self.tail
        self._t[i] = t
        self._x[i] = hand
        self._has_v[i] = velocity is not None
        if velocity is None:
            self._without_v += 1
        else:
            self._v[i] = velocity
        self.tail += 1

    def _grow(self) -> None:
        size = 2 * len(self._t)
        self._t = np.resize(self._t, size)
        self._x = np.resize(self._x, (size, 3))
        self._v = np.resize(self._v, (size, 3))
        self._has_v = np.resize(self._has_v, size)

    def trim(self, earliest_excluded: float) -> None:
        """Drop samples at or before ``earliest_excluded``."""
        while self.head < self.tail and self._t[self.head] <= earliest_excluded:
            if not self._has_v[self.head]:
                self._without_v -= 1
            self.head += 1


class PredictorCore:
    """One window and one model per cell; both restart when a new trial (or session) begins,
    so a cell's predictions do not depend on what other cells or earlier trials did."""

    def __init__(
        self,
        model: Callable[[], Model],
        window_s: float,
        horizon_s: float,
        *,
        gap_s: float = 0.1,
        jump_m: float = 0.2,
        freeze_frames: int = 5,
        recover_frames: int = 10,
        unknown_speed_m_s: float = 2.0,
    ) -> None:
        if window_s <= 0 or horizon_s < 0:
            raise ValueError(f"window {window_s} s and horizon {horizon_s} s must be positive")
        self.new_model = model
        self.model_name = model().name
        self.window_s = window_s
        self.horizon_s = horizon_s
        self.gap_s = gap_s
        self.jump_m = jump_m
        self.freeze_frames = freeze_frames
        self.recover_frames = recover_frames
        self.unknown_speed_m_s = unknown_speed_m_s
        self.faults: Counter[str] = Counter()  # gap, jump, frozen: onsets seen
        self._tracks: dict[str, _Track] = {}

    def reset(self, cell: str) -> None:
        """Forget ``cell``'s window and model (its frames started again: a restarted tracker; or
        the cell went idle and the service lets it go)."""
        self._tracks.pop(cell, None)

    def tracks(self) -> int:
        """Cells with a window held."""
        return len(self._tracks)

    def step(
        self, cell: str, session: str, trial: int, t: float, hand: Vec3, velocity: Vec3 | None
    ) -> Prediction:
        result = self.step_batch([WindowSample(cell, session, trial, t, hand, velocity)])[0]
        if isinstance(result, InputError):
            raise result
        return result

    def _model_for(self, cell: str) -> Model:
        """A fresh model for ``cell``; GP models get their restart phase from the cell's name, so
        cells that begin together do not all restart on the same tick."""
        from services.predictor.gp.models import StateSpaceGP  # optional: numba

        model = self.new_model()
        if isinstance(model, StateSpaceGP):
            model.stagger(zlib.crc32(cell.encode()))
        return model

    def _window(self, s: WindowSample) -> _Track:
        """The cell's track with ``s`` appended and the window trimmed."""
        key = (s.session, s.trial)
        track = self._tracks.get(s.cell)
        if track is None or track.key != key:
            track = self._tracks[s.cell] = _Track(key, self._model_for(s.cell))
        elif s.t <= track.t[-1]:
            raise InputError(
                Rejection.OUT_OF_ORDER, f"stamp {s.t} not after {track.t[-1]} in cell {s.cell!r}"
            )
        else:
            self._check_faults(track, s)
        track.append(s.t, s.hand, s.velocity)
        # The window is (t - w, t]: at 34 Hz, w = 2.0 s holds the paper's 68 frames.
        track.trim(s.t - self.window_s + 1e-9)
        return track

    def _check_faults(self, track: _Track, s: WindowSample) -> None:
        """Flag a gap, jump or freeze between the track's newest sample and ``s``."""
        last_t, last_x = float(track.t[-1]), track.x[-1]
        dt = s.t - last_t
        step = math.dist(s.hand, (float(last_x[0]), float(last_x[1]), float(last_x[2])))
        track.identical = track.identical + 1 if step == 0.0 else 0
        track.since_fault += 1
        sigma = None
        if dt > self.gap_s:
            self.faults["gap"] += 1
            sigma = self.unknown_speed_m_s * (dt + self.horizon_s)
        if step > self.jump_m:
            self.faults["jump"] += 1
            sigma = step + self.unknown_speed_m_s * (dt + self.horizon_s)
        if track.identical >= self.freeze_frames - 1:
            if track.identical == self.freeze_frames - 1:
                self.faults["frozen"] += 1
            frozen_s = s.t - float(track.t[max(0, len(track.t) - track.identical)])
            sigma = max(sigma or 0.0, self.unknown_speed_m_s * (frozen_s + self.horizon_s))
        if sigma is not None:
            track.since_fault = 0
            track.fault_sigma = sigma

    def _after_fault(self, track: _Track, p: Prediction) -> Prediction:
        """``p`` as the core reports it: not valid, and at least the fault's variance, while the
        track has not recovered from its last fault."""
        if track.since_fault >= self.recover_frames:
            return p
        floor = track.fault_sigma**2
        variance = (max(p.variance[0], floor), max(p.variance[1], floor), max(p.variance[2], floor))
        return Prediction(False, p.mean, variance, p.fit_ms, p.hyperparameters)

    def step_batch(self, samples: list[WindowSample]) -> list[Prediction | InputError]:
        """Advance many cells at once; the GP fits run as one batch per round of distinct cells.

        ``fit_ms`` of a batched prediction is the batch's time shared equally by its cells.
        """
        cells = [s.cell for s in samples]
        if len(set(cells)) < len(cells):  # a cell twice: its frames must be fitted in order
            first_again = next(i for i, c in enumerate(cells) if c in cells[:i])
            return self.step_batch(samples[:first_again]) + self.step_batch(samples[first_again:])
        from services.predictor.gp.models import GPJob, StateSpaceGP, fit_batch  # optional: numba

        results: list[Prediction | InputError | None] = [None] * len(samples)
        tracks: list[_Track | None] = [None] * len(samples)
        jobs: list[tuple[int, GPJob]] = []
        for i, sample in enumerate(samples):
            try:
                track = tracks[i] = self._window(sample)
            except InputError as err:
                results[i] = err
                continue
            model = track.model
            if isinstance(model, StateSpaceGP):
                job = model.job(track.t, track.x, track.velocities(), self.horizon_s)
                if job is not None:  # fitted below with the other cells
                    jobs.append((i, job))
                    continue
            started = time.perf_counter()
            p = model.predict(track.t, track.x, track.velocities(), self.horizon_s)
            results[i] = Prediction(
                p.valid, p.mean, p.variance, (time.perf_counter() - started) * 1e3, p.hyperparameters
            )
        if jobs:
            for (i, _), p in zip(jobs, fit_batch([job for _, job in jobs]), strict=True):
                results[i] = p
        out: list[Prediction | InputError] = []
        for r, fitted in zip(results, tracks, strict=True):
            if isinstance(r, Prediction) and fitted is not None:
                r = self._after_fault(fitted, r)
            if r is not None:
                out.append(r)
        return out

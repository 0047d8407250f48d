"""``hapticflow predict-eval``: prediction error at the horizon on recorded sessions (paper Table 2).

Each trial is replayed through the predictor core, frame by frame, exactly as the service runs
it. Every valid prediction made at time t is compared with the recorded hand at t + h (linear
interpolation between the two recorded samples around it; predictions whose target time lies
past the trial's last sample are not scored; each result counts the frames left out for either
reason, ``not_valid`` and ``past_end``, out of ``frames``). RMSE is per axis over all scored
predictions, in m;
MAPE is |error| / |actual| per axis, in %, over the axes whose |actual| ≥ 5 cm (robot-frame
coordinates near zero would make it meaningless). ``moving`` repeats both over the frames where
the hand moves faster than 0.1 m/s, the part of a trial the prediction is for.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from services.dataio.trials import load_trial_arrays
from services.predictor.core import PredictorCore, make_model

MAPE_MIN_M = 0.05
MOVING_M_S = 0.1


@dataclass(frozen=True)
class Trial:
    name: str
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray | None


@dataclass(frozen=True)
class Result:
    model: str
    window_s: float
    horizon_frac: float
    horizon_s: float
    rmse_m: float
    mape_pct: float
    n: int
    rmse_moving_m: float
    mape_moving_pct: float
    n_moving: int
    frames: int
    not_valid: int
    past_end: int


@dataclass(frozen=True)
class _Scored:
    err: np.ndarray
    actual: np.ndarray
    moving: np.ndarray
    frames: int
    not_valid: int
    past_end: int


def load_trials(paths: Iterable[Path]) -> list[Trial]:
    """Trials of MCAP sessions or tracker CSV files (the import format)."""
    return [Trial(f"{a.path.name}#{a.index}", a.t, a.hand, a.velocity) for a in load_trial_arrays(paths)]


def _errors(trial: Trial, model: str, window_s: float, horizon_s: float) -> _Scored:
    """Per scored prediction: error (n, 3), actual (n, 3), whether the hand was moving; what was not."""
    core = PredictorCore(lambda: make_model(model), window_s, horizon_s)
    errs, actual, moving = [], [], []
    not_valid = past_end = 0
    speed = np.linalg.norm(np.gradient(trial.x, trial.t, axis=0), axis=1) if len(trial.t) > 1 else np.zeros(1)
    for k in range(len(trial.t)):
        vel = tuple(trial.v[k]) if trial.v is not None else None
        p = core.step("eval", trial.name, 0, float(trial.t[k]), tuple(trial.x[k]), vel)
        target = trial.t[k] + horizon_s
        if not p.valid:
            not_valid += 1
            continue
        if target > trial.t[-1]:
            past_end += 1
            continue
        truth = np.array([np.interp(target, trial.t, trial.x[:, a]) for a in range(3)])
        errs.append(np.array(p.mean) - truth)
        actual.append(truth)
        moving.append(speed[k] > MOVING_M_S)
    return _Scored(
        np.array(errs).reshape(-1, 3),
        np.array(actual).reshape(-1, 3),
        np.array(moving, dtype=bool),
        len(trial.t),
        not_valid,
        past_end,
    )


def _scores(err: np.ndarray, actual: np.ndarray) -> tuple[float, float]:
    if len(err) == 0:
        return float("nan"), float("nan")
    rmse = float(np.sqrt(np.mean(err**2)))
    mask = np.abs(actual) >= MAPE_MIN_M
    mape = float(np.mean(np.abs(err[mask]) / np.abs(actual[mask])) * 100) if mask.any() else float("nan")
    return rmse, mape


def evaluate(
    trials: Sequence[Trial], models: Sequence[str], window_s: float, horizon_fracs: Sequence[float]
) -> list[Result]:
    results = []
    for model in models:
        for frac in horizon_fracs:
            horizon = window_s * frac
            parts = [_errors(tr, model, window_s, horizon) for tr in trials]
            err = np.vstack([p.err for p in parts])
            act = np.vstack([p.actual for p in parts])
            mov = np.concatenate([p.moving for p in parts])
            rmse, mape = _scores(err, act)
            rmse_m, mape_m = _scores(err[mov], act[mov])
            results.append(
                Result(
                    model, window_s, frac, horizon, rmse, mape, len(err), rmse_m, mape_m, int(mov.sum()),
                    frames=sum(p.frames for p in parts),
                    not_valid=sum(p.not_valid for p in parts),
                    past_end=sum(p.past_end for p in parts),
                )
            )  # fmt: skip
    return results


def as_json(results: Sequence[Result], default_model: str) -> dict[str, object]:
    return {"default_model": default_model, "results": [asdict(r) for r in results]}

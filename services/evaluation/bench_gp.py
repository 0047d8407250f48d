"""``hapticflow bench gp``: the paper's Table 1 on this machine, against scikit-learn in the same run.

For each window (0.5 … 3.0 s) the same 150 consecutive ticks of a real reach (rest, reach, hold)
are fed to every model as the service would: the window slides by one frame, hyperparameters are
refit warm-started from the previous tick, and mean and variance at the horizon are produced. The
time of each update is measured with ``perf_counter`` on one thread. scikit-learn's
GaussianProcessRegressor (same kernel, same bounds, L-BFGS-B, warm-started from its previous
kernel) fits the three position axes as the reference.

Log-likelihood: the sum over the model's GPs of the value it reached, and, as ``loglik_gap``, the
median shortfall against a fully converged optimiser (multi-start, tight tolerance) on the same
windows (for ``egp`` over its six GPs, for ``cgp`` over its three GPs of the centred positions,
for the others over the three position GPs).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from schemas.timing import FRAME_PERIOD_S
from services.dataio.sessions import SESSIONS_DIR, load_session
from services.predictor.gp.models import (
    CONVERGED,
    BasicGP,
    CenteredGP,
    EnhancedGP,
    GPSettings,
    HodlrGP,
    velocities,
)
from services.predictor.gp.statespace import maximise

WINDOWS_S = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
TICKS = 150
FRAME_S = FRAME_PERIOD_S
STARTS = ([0.1, 0.5, 0.003], [1.0, 2.0, 0.01], [0.01, 0.1, 0.001], [0.5, 5.0, 0.003], [2.0, 0.2, 0.02])


def reach_segment(path: Path | None = None, trial: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Times and hand positions of one trial of a session (default: the first real reach)."""
    session = load_session(path or SESSIONS_DIR / "real" / "kinesis-cc25.mcap")
    frames = [f for f in session.frames if f.trial == trial]
    return np.array([f.stamp for f in frames]), np.array([f.hand for f in frames])


def _first_tick(t: np.ndarray, x: np.ndarray, window: int) -> int:
    """Start so that the 150 ticks cover the reach: onset about a third of the way in."""
    speed = np.linalg.norm(np.gradient(x, t, axis=0), axis=1)
    onset = int(np.argmax(speed > 0.1))
    return int(np.clip(onset - TICKS // 3, window, len(t) - TICKS))


def converged_loglik(t: np.ndarray, y: np.ndarray) -> float:
    lo, hi = GPSettings().bounds()
    return max(
        maximise(t, y, np.log(np.array(s)), np.eye(3) * 0.1, lo, hi, CONVERGED.max_iter, CONVERGED.gtol)[1]
        for s in STARTS
    )


class SklearnReference:
    """scikit-learn's GPR per position axis: the same Matérn-3/2 + white noise, same bounds."""

    name = "sklearn"

    def __init__(self) -> None:
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

        s = GPSettings()
        sb, lb, nb = s.sigma_bounds, s.length_bounds, s.noise_bounds
        kernel = ConstantKernel(s.sigma**2, (sb[0] ** 2, sb[1] ** 2)) * Matern(
            s.length, lb, nu=1.5
        ) + WhiteKernel(s.noise**2, (nb[0] ** 2, nb[1] ** 2))
        self._gpr = GaussianProcessRegressor
        self.kernels = [kernel] * 3
        self.logliks = np.zeros(3)

    def update(self, t: np.ndarray, x: np.ndarray, horizon_s: float) -> None:
        rel = (t - t[-1])[:, None]
        for axis in range(3):
            gp = self._gpr(self.kernels[axis], alpha=1e-10).fit(rel, x[:, axis])
            gp.predict(np.array([[horizon_s]]), return_std=True)
            self.kernels[axis] = gp.kernel_
            self.logliks[axis] = gp.log_marginal_likelihood_value_


Window = Callable[[int], tuple[np.ndarray, np.ndarray, np.ndarray]]


def _updater(name: str, win: Window, horizon: float) -> Callable[[int], float]:
    """One update of model ``name`` at tick k; returns the total log-likelihood reached."""
    if name == "sklearn":
        ref = SklearnReference()

        def update_sklearn(k: int) -> float:
            t, x, _v = win(k)
            ref.update(t, x, horizon)
            return float(ref.logliks.sum())

        return update_sklearn
    model: Any = {"basic": BasicGP, "holrd": HodlrGP, "egp": EnhancedGP, "cgp": CenteredGP}[name]()

    def update(k: int) -> float:
        t, x, _v = win(k)
        p = model.predict(t, x, None, horizon)
        return float(sum(v for key, v in p.hyperparameters.items() if key.endswith("_loglik")))

    return update


def _time_model(update: Callable[[int], float], ticks: range) -> tuple[list[float], list[float]]:
    times, logliks = [], []
    for k in ticks:
        started = time.perf_counter()
        ll = update(k)
        times.append((time.perf_counter() - started) * 1e3)
        logliks.append(ll)
    return times, logliks


def bench(
    windows_s: tuple[float, ...] = WINDOWS_S,
    horizon_frac: float = 0.15,
    models: tuple[str, ...] = ("basic", "holrd", "egp", "cgp", "sklearn"),
) -> dict[str, Any]:
    t_all, x_all = reach_segment()
    v_all = velocities(t_all, x_all, None)
    result: dict[str, Any] = {"window_s": list(windows_s), "ticks": TICKS, "models": {}}
    per_model: dict[str, dict[str, list[float]]] = {
        m: {"median_ms": [], "p99_ms": [], "loglik": [], "loglik_gap": []} for m in models
    }
    warnings.filterwarnings("ignore", module="sklearn")
    for window_s in windows_s:
        n = round(window_s / FRAME_S)
        horizon = window_s * horizon_frac
        k0 = _first_tick(t_all, x_all, n)
        ticks = range(k0, k0 + TICKS)

        def win(k: int, n: int = n) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            return t_all[k - n + 1 : k + 1], x_all[k - n + 1 : k + 1], v_all[k - n + 1 : k + 1]

        # converged references on every 10th tick
        sample = list(ticks)[::10]
        best_pos = {
            k: sum(converged_loglik(win(k)[0] - win(k)[0][-1], win(k)[1][:, a]) for a in range(3))
            for k in sample
        }
        best_centred = {
            k: sum(
                converged_loglik(win(k)[0] - win(k)[0][-1], win(k)[1][:, a] - win(k)[1][-1, a])
                for a in range(3)
            )
            for k in sample
        }
        best_vel = {
            k: sum(converged_loglik(win(k)[0] - win(k)[0][-1], win(k)[2][:, a]) for a in range(3))
            for k in sample
        }
        for name in models:
            update = _updater(name, win, horizon)
            times, logliks = _time_model(update, ticks)
            by_tick = dict(zip(ticks, logliks, strict=True))
            if name == "egp":
                gaps = [best_pos[k] + best_vel[k] - by_tick[k] for k in sample]
            elif name == "cgp":  # its GPs see the positions relative to the newest sample
                gaps = [best_centred[k] - by_tick[k] for k in sample]
            else:
                gaps = [best_pos[k] - by_tick[k] for k in sample]
            row = per_model[name]
            row["median_ms"].append(float(np.median(times)))
            row["p99_ms"].append(float(np.percentile(times, 99)))
            row["loglik"].append(float(np.median(logliks)))
            row["loglik_gap"].append(float(np.median(gaps)))
    if "sklearn" in per_model:
        reference_ms = per_model["sklearn"]["median_ms"]
        for row in per_model.values():
            row["speedup_vs_sklearn"] = [
                r / m if m else float("nan") for r, m in zip(reference_ms, row["median_ms"], strict=True)
            ]
    result["models"] = per_model
    result["paper_ms"] = {
        "basic": [11.66, 20.33, 22.17, 30.04, 36.78, 44.23],
        "holrd": [1.09, 1.99, 2.42, 3.82, 3.81, 5.54],
        "egp": [1.58, 2.00, 2.71, 3.35, 4.39, 5.62],
    }
    return result


def table(result: dict[str, Any]) -> str:
    lines = [
        "| window (s) | "
        + " | ".join(f"{m} ms (p99)" for m in result["models"])
        + " | "
        + " | ".join(f"{m} LL (gap)" for m in result["models"])
        + " |"
    ]
    lines.append("|" + "---|" * (1 + 2 * len(result["models"])))
    for i, w in enumerate(result["window_s"]):
        cells = [f"{r['median_ms'][i]:.2f} ({r['p99_ms'][i]:.2f})" for r in result["models"].values()]
        cells += [f"{r['loglik'][i]:.1f} ({r['loglik_gap'][i]:.3f})" for r in result["models"].values()]
        lines.append(f"| {w} | " + " | ".join(cells) + " |")
    return "\n".join(lines)

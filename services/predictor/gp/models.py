"""The paper's GP predictors (§III–IV): ``basic``, ``holrd`` and ``egp``, behind the core's interface.

All use the Matérn-3/2 kernel k(τ) = σ²(1 + √3|τ|/l)·exp(−√3|τ|/l) plus white noise σn², with
hyperparameters θ = (σ, l, σn) refit on every tick by maximising the log marginal likelihood
(eq. 5) within bounds, warm-started from the previous tick. Inputs are times relative to the
newest sample, so uneven spacing and dropped frames are handled as they are.

- ``basic``: one exact GP per axis on position, dense Cholesky, L-BFGS-B with the analytic
  gradient; the prediction is the posterior at t + h (zero-mean prior, as in the paper).
- ``holrd``: the same GP solved with george's HODLRSolver (Ambikasaran et al., the paper's [27]).
- ``egp``: Algorithm 1 — per axis a GP on position and one on velocity (the tracker's velocity
  when frames carry it, else finite differences); x̂(t+h) = x̂(t) + v̂·h, with x̂(t) the position
  GP's posterior mean at t and v̂ the velocity GP's at t + h. The six GPs are exact Matérn-3/2
  state-space models (``statespace.py``), fitted in one compiled batch.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.optimize import minimize

from schemas.messages import Vec3
from services.predictor.gp.statespace import fit_predict
from services.predictor.prediction import Prediction

MIN_SAMPLES = 4  # fewer points cannot pin three hyperparameters: hold the last sample


@dataclass(frozen=True)
class GPSettings:
    """Initial hyperparameters (§IV: l = 0.5, σm = 0.003 read as the noise std, m) and their bounds."""

    sigma: float = 0.1
    length: float = 0.5
    noise: float = 0.003
    sigma_bounds: tuple[float, float] = (1e-4, 10.0)
    length_bounds: tuple[float, float] = (0.02, 20.0)
    noise_bounds: tuple[float, float] = (1e-4, 0.1)
    max_iter: int = 30
    gtol: float = 2e-2  # gradient norm in log-parameter space: well under 0.05 nats from the optimum
    restart_every: int = 8  # ticks between a GP's extra climb from a fresh start (0: never)

    def theta0(self) -> np.ndarray:
        return np.log(np.array([self.sigma, self.length, self.noise]))

    def restarts(self) -> np.ndarray:
        """Fresh starting points cycled through by the periodic restarts (log σ, log l, log σn)."""
        return np.log(
            np.array(
                [
                    [self.sigma, self.length, self.noise],
                    [1.0, 2.0, 0.01],
                    [0.01, 0.1, 0.001],
                    [0.5, 5.0, 0.003],
                ]
            )
        )

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.log(np.array([self.sigma_bounds[0], self.length_bounds[0], self.noise_bounds[0]]))
        hi = np.log(np.array([self.sigma_bounds[1], self.length_bounds[1], self.noise_bounds[1]]))
        return lo, hi


def _vec(a: np.ndarray | list[float]) -> Vec3:
    return (float(a[0]), float(a[1]), float(a[2]))


def _hold(x: np.ndarray) -> Prediction:
    return Prediction(False, _vec(x[-1]), (0.0, 0.0, 0.0), 0.0)


def _finite(*arrays: np.ndarray) -> bool:
    """No NaN or infinity (a sum propagates both; one reduction per array on the hot path)."""
    return all(math.isfinite(float(a.sum())) for a in arrays)


def velocities(t: np.ndarray, x: np.ndarray, v: np.ndarray | None) -> np.ndarray:
    """The tracker's velocities if every sample has one, else finite differences on the times."""
    if v is not None:
        return v
    return np.gradient(x, t, axis=0, edge_order=1)


@dataclass
class GPJob:
    """One model's share of a batched fit: its GPs' data and what the prediction needs."""

    model: StateSpaceGP
    t: np.ndarray  # input times (the filter only sees their differences and the horizon)
    ys: np.ndarray  # (GPs, n) targets
    last: np.ndarray  # the newest hand position
    horizon: float


class StateSpaceGP:
    """Models whose GPs are exact Matérn-3/2 state-space GPs; many fit together in ``fit_batch``."""

    name = "statespace"
    n_gps = 3
    gp_names: tuple[str, ...] = ("x", "y", "z")

    def __init__(self, settings: GPSettings | None = None) -> None:
        self.settings = settings or GPSettings()
        self.lo, self.hi = self.settings.bounds()
        self.restarts = self.settings.restarts()
        self.thetas = np.tile(self.settings.theta0(), (self.n_gps, 1))
        self.hinvs = np.tile(np.eye(3) * 0.1, (self.n_gps, 1, 1))
        self.tick = 0  # fits so far; GP j restarts when (tick + j) % restart_every == 0
        self.hyper_keys = [f"{n}_{q}" for n in self.gp_names for q in ("sigma", "length", "noise", "loglik")]

    def stagger(self, phase: int) -> None:
        """Shift this model's restart ticks by ``phase`` so that many cells started together do
        not all restart on the same tick (a cell's own results do not depend on other cells)."""
        self.tick += phase

    def targets(self, t: np.ndarray, x: np.ndarray, v: np.ndarray | None) -> np.ndarray:
        raise NotImplementedError

    @staticmethod
    def combine(out: np.ndarray, last: np.ndarray, horizons: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance at the horizon for J jobs: ``out`` is (J, GPs, 7), ``last`` (J, 3)."""
        raise NotImplementedError

    def job(self, t: np.ndarray, x: np.ndarray, v: np.ndarray | None, horizon_s: float) -> GPJob | None:
        if len(t) < MIN_SAMPLES:
            return None
        return GPJob(self, t, self.targets(t, x, v), x[-1], horizon_s)

    def predict(self, t: np.ndarray, x: np.ndarray, v: np.ndarray | None, horizon_s: float) -> Prediction:
        job = self.job(t, x, v, horizon_s)
        if job is None:
            return _hold(x)
        return fit_batch([job])[0]


def fit_batch(jobs: list[GPJob]) -> list[Prediction]:
    """Refit every GP of every job in one compiled call and predict; state goes back to each model.

    All jobs must come from models of one class and one ``GPSettings`` (a core's cells do). A job
    whose fit degenerates (non-finite θ or prediction) gets the hold prediction, and its model
    goes back to the θ it had before. ``fit_ms`` of each prediction is the batch's time shared
    equally by its jobs. This runs for every cell on every tick: per-job Python is kept to a few
    list operations, everything else is one array operation per batch.
    """
    if not jobs:
        return []
    started = time.perf_counter()
    first = jobs[0].model
    cls, settings, k = type(first), first.settings, first.n_gps
    for job in jobs:
        if type(job.model) is not cls or not (
            job.model.settings is settings or job.model.settings == settings
        ):
            raise ValueError("fit_batch needs jobs of one model class with one GPSettings")
    n_jobs = len(jobs)
    lengths = np.fromiter((len(job.t) for job in jobs), dtype=np.int64, count=n_jobs)
    t_offsets = np.zeros(n_jobs + 1, dtype=np.int64)
    np.cumsum(lengths, out=t_offsets[1:])
    y_offsets = np.zeros(n_jobs * k + 1, dtype=np.int64)
    np.cumsum(np.repeat(lengths, k), out=y_offsets[1:])
    thetas = np.concatenate([job.model.thetas for job in jobs])  # (J·GPs, 3), a copy
    hinvs = np.concatenate([job.model.hinvs for job in jobs])
    ticks = np.fromiter((job.model.tick for job in jobs), dtype=np.int64, count=n_jobs)
    horizons = np.fromiter((job.horizon for job in jobs), dtype=float, count=n_jobs)
    out = np.zeros((n_jobs * k, 7))
    fit_predict(
        np.concatenate([job.t for job in jobs]),
        np.concatenate([job.ys.ravel() for job in jobs]),
        t_offsets,
        y_offsets,
        k,
        thetas,
        hinvs,
        ticks,
        first.lo,
        first.hi,
        horizons,
        settings.max_iter,
        settings.gtol,
        first.restarts,
        settings.restart_every,
        out,
    )
    by_job = out.reshape(n_jobs, k, 7)
    last = np.stack([job.last for job in jobs])
    means, variances = cls.combine(by_job, last, horizons)
    variances = np.maximum(variances, 0.0)
    good = (
        np.isfinite(means).all(axis=1)
        & np.isfinite(variances).all(axis=1)
        & np.isfinite(thetas).reshape(n_jobs, -1).all(axis=1)
        & np.isfinite(by_job[:, :, 0]).all(axis=1)  # the log-likelihoods reached
    ).tolist()
    hyper = np.concatenate([np.exp(thetas), out[:, :1]], axis=1).reshape(n_jobs, 4 * k).tolist()
    mean_rows, var_rows = means.tolist(), variances.tolist()
    share = (time.perf_counter() - started) * 1e3 / n_jobs
    predictions = []
    for j, job in enumerate(jobs):
        model = job.model
        model.tick += 1
        if good[j]:  # the model's state becomes its rows of this batch (views: nothing copied)
            model.thetas = thetas[j * k : (j + 1) * k]
            model.hinvs = hinvs[j * k : (j + 1) * k]
            hyperparameters = dict(zip(model.hyper_keys, hyper[j], strict=True))
            predictions.append(
                Prediction(True, _vec(mean_rows[j]), _vec(var_rows[j]), share, hyperparameters)
            )
        else:  # a degenerate window: the model keeps the θ it had before (reset if that was bad)
            if not _finite(model.thetas):
                model.thetas = np.tile(settings.theta0(), (k, 1))
            model.hinvs = np.tile(np.eye(3) * 0.1, (k, 1, 1))
            predictions.append(Prediction(False, _vec(last[j]), (0.0, 0.0, 0.0), share))
    return predictions


class EnhancedGP(StateSpaceGP):
    """``egp``: Algorithm 1 on six exact state-space GPs (x, y, z position and velocity)."""

    name = "egp"
    n_gps = 6
    gp_names = ("px", "py", "pz", "vx", "vy", "vz")

    def targets(self, t: np.ndarray, x: np.ndarray, v: np.ndarray | None) -> np.ndarray:
        return np.vstack([x.T, velocities(t, x, v).T])

    @staticmethod
    def combine(out: np.ndarray, last: np.ndarray, horizons: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = horizons[:, None]
        mean = out[:, 0:3, 1] + out[:, 3:6, 3] * h
        var = np.maximum(out[:, 0:3, 2], 0.0) + h**2 * np.maximum(out[:, 3:6, 4], 0.0)
        return mean, var


class CenteredGP(StateSpaceGP):
    """``cgp`` (beyond the paper): per axis one exact Matérn-3/2 GP on the position *relative to
    the newest sample*, extrapolated to t + h by its own state (position and derivative).

    The paper's zero-mean problem is that the prior pulls long predictions toward the robot's
    origin; centring the prior on the newest sample makes it pull toward "the hand stays", and the
    GP's derivative state carries the motion. One GP per axis instead of EGP's two, and no noisy
    finite-difference velocities: measured with ``hapticflow predict-eval`` it is the most accurate
    model on reaches here (see the README).
    """

    name = "cgp"
    n_gps = 3

    def targets(self, t: np.ndarray, x: np.ndarray, v: np.ndarray | None) -> np.ndarray:
        return (x - x[-1]).T

    @staticmethod
    def combine(out: np.ndarray, last: np.ndarray, horizons: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return last + out[:, :, 3], out[:, :, 4]


CONVERGED = GPSettings(max_iter=500, gtol=1e-8)


# -- dense exact GP (basic) --------------------------------------------------------------------


def matern32(tau: np.ndarray, sigma: float, length: float) -> np.ndarray:
    r = math.sqrt(3.0) * np.abs(tau) / length
    return sigma**2 * (1.0 + r) * np.exp(-r)


def dense_loglik_grad(theta: np.ndarray, t: np.ndarray, y: np.ndarray) -> tuple[float, np.ndarray]:
    """Log marginal likelihood (eq. 5) and its analytic gradient in θ = log(σ, l, σn)."""
    sigma, length, noise = np.exp(theta)
    tau = np.abs(t[:, None] - t[None, :])
    r = math.sqrt(3.0) * tau / length
    e = np.exp(-r)
    k_f = sigma**2 * (1.0 + r) * e
    k = k_f + noise**2 * np.eye(len(t))
    factor = cho_factor(k, lower=True, check_finite=False)
    alpha = cho_solve(factor, y, check_finite=False)
    log_det = 2.0 * np.sum(np.log(np.diag(factor[0])))
    ll = -0.5 * (y @ alpha) - 0.5 * log_det - 0.5 * len(t) * math.log(2.0 * math.pi)
    k_inv = cho_solve(factor, np.eye(len(t)), check_finite=False)
    w = np.outer(alpha, alpha) - k_inv
    d_sigma = 2.0 * k_f  # dK/dlog σ
    d_length = sigma**2 * r * r * e  # dK/dlog l
    d_noise = 2.0 * noise**2 * np.eye(len(t))
    grad = 0.5 * np.array([np.sum(w * d_sigma), np.sum(w * d_length), np.sum(w * d_noise)])
    return float(ll), grad


def dense_predict(theta: np.ndarray, t: np.ndarray, y: np.ndarray, t_star: float) -> tuple[float, float]:
    """Posterior mean and variance of f at ``t_star``."""
    sigma, length, noise = np.exp(theta)
    k = matern32(t[:, None] - t[None, :], sigma, length) + noise**2 * np.eye(len(t))
    k_star = matern32(t - t_star, sigma, length)
    factor = cho_factor(k, lower=True, check_finite=False)
    mean = float(k_star @ cho_solve(factor, y, check_finite=False))
    var = float(sigma**2 - k_star @ cho_solve(factor, k_star, check_finite=False))
    return mean, max(var, 0.0)


class _PerAxisGP:
    """Shared driver of ``basic`` and ``holrd``: per axis, refit θ from the last tick, then predict."""

    name = "base"

    def __init__(self, settings: GPSettings | None = None) -> None:
        self.settings = settings or GPSettings()
        lo, hi = self.settings.bounds()
        self.scipy_bounds = list(zip(lo, hi, strict=True))
        self.thetas = np.tile(self.settings.theta0(), (3, 1))
        self.logliks = np.zeros(3)

    def reset(self) -> None:
        self.thetas[:] = self.settings.theta0()

    def fit_axis(self, axis: int, t: np.ndarray, y: np.ndarray) -> None:
        raise NotImplementedError

    def climb(self, axis: int, neg_loglik_grad: Callable[[np.ndarray], tuple[float, np.ndarray]]) -> None:
        """L-BFGS-B (the paper's optimiser) from the previous tick's θ of this axis."""
        res = minimize(
            neg_loglik_grad,
            self.thetas[axis],
            jac=True,
            method="L-BFGS-B",
            bounds=self.scipy_bounds,
            options={"maxiter": self.settings.max_iter},
        )
        self.thetas[axis] = res.x
        self.logliks[axis] = -float(res.fun)

    def predict_axis(self, axis: int, t: np.ndarray, y: np.ndarray, t_star: float) -> tuple[float, float]:
        raise NotImplementedError

    def predict(self, t: np.ndarray, x: np.ndarray, v: np.ndarray | None, horizon_s: float) -> Prediction:
        if len(t) < MIN_SAMPLES:
            return _hold(x)
        rel = t - t[-1]
        mean, var = np.zeros(3), np.zeros(3)
        previous = self.thetas.copy()
        try:
            for axis in range(3):
                self.fit_axis(axis, rel, x[:, axis])
                mean[axis], var[axis] = self.predict_axis(axis, rel, x[:, axis], horizon_s)
        except (np.linalg.LinAlgError, ValueError):
            self.thetas[:] = previous
            return _hold(x)
        if not _finite(mean, var):
            self.thetas[:] = previous
            return _hold(x)
        hyper = {}
        for axis, n in enumerate("xyz"):
            s, ell, noise = np.exp(self.thetas[axis])
            hyper.update(
                {
                    f"{n}_sigma": float(s),
                    f"{n}_length": float(ell),
                    f"{n}_noise": float(noise),
                    f"{n}_loglik": float(self.logliks[axis]),
                }
            )
        return Prediction(True, _vec(mean), _vec(var), 0.0, hyper)


class BasicGP(_PerAxisGP):
    """``basic``: exact GP per axis, dense Cholesky, analytic gradient, L-BFGS-B."""

    name = "basic"

    def fit_axis(self, axis: int, t: np.ndarray, y: np.ndarray) -> None:
        def objective(theta: np.ndarray) -> tuple[float, np.ndarray]:
            ll, grad = dense_loglik_grad(theta, t, y)
            return -ll, -grad

        self.climb(axis, objective)

    def predict_axis(self, axis: int, t: np.ndarray, y: np.ndarray, t_star: float) -> tuple[float, float]:
        return dense_predict(self.thetas[axis], t, y, t_star)


class HodlrGP(_PerAxisGP):
    """``holrd``: george's GP with the HODLR direct solver (Ambikasaran et al. 2016)."""

    name = "holrd"

    def __init__(self, settings: GPSettings | None = None) -> None:
        super().__init__(settings)
        import george
        from george import kernels

        self._george = george
        self._kernels = kernels

    def _gp(self, theta: np.ndarray, t: np.ndarray) -> object:
        sigma, length, noise = np.exp(theta)
        kernel = sigma**2 * self._kernels.Matern32Kernel(metric=length**2)
        gp = self._george.GP(
            kernel, white_noise=2.0 * math.log(noise), fit_white_noise=True, solver=self._george.HODLRSolver
        )
        gp.compute(t)
        return gp

    def fit_axis(self, axis: int, t: np.ndarray, y: np.ndarray) -> None:
        def objective(theta: np.ndarray) -> tuple[float, np.ndarray]:
            gp = self._gp(theta, t)
            ll = gp.log_likelihood(y, quiet=True)  # type: ignore[attr-defined]
            # george's parameters: log σ², log l² (metric), log σn²: chain rule to log(σ, l, σn)
            grad = gp.grad_log_likelihood(y, quiet=True)  # type: ignore[attr-defined]
            names = gp.get_parameter_names()  # type: ignore[attr-defined]
            g = dict(zip(names, grad, strict=True))
            d = np.array(
                [
                    2.0 * g["kernel:k1:log_constant"],
                    2.0 * g["kernel:k2:metric:log_M_0_0"],
                    2.0 * g["white_noise:value"],
                ]
            )
            if not np.isfinite(ll):
                return 1e25, np.zeros(3)
            return -float(ll), -d

        self.climb(axis, objective)

    def predict_axis(self, axis: int, t: np.ndarray, y: np.ndarray, t_star: float) -> tuple[float, float]:
        gp = self._gp(self.thetas[axis], t)
        mu, var = gp.predict(y, np.array([t_star]), return_var=True)  # type: ignore[attr-defined]
        return float(mu[0]), float(max(var[0], 0.0))

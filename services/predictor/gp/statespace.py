"""Exact O(n) Matérn-3/2 GP regression as a 2-state linear SDE (Kalman filter), compiled with numba.

A GP with kernel k(τ) = σ²(1 + √3|τ|/l)·exp(−√3|τ|/l) is exactly the stationary solution of
dx = F x dt + L dW with x = (f, f'), F = [[0, 1], [−λ², −2λ]], λ = √3/l, P∞ = diag(σ², λ²σ²).
For any (uneven) input times, filtering the observations y_k = f(t_k) + ε_k, ε ~ N(0, σn²) gives
the exact log marginal likelihood (eq. 5) as the sum of the innovations' log densities, and the
exact posterior of f at the last input and at any later time — all a prediction needs — in O(n)
instead of O(n³). This is the hot path: hyperparameters are refit every tick for many GPs, so
the filter, its finite-difference gradient and a bounded BFGS run compiled, batched over GPs.

Parameters are θ = (log σ, log l, log σn); bounds are boxes on θ.
"""

from __future__ import annotations

import math

import numba
import numpy as np

LOG_2PI = math.log(2.0 * math.pi)


@numba.njit(cache=True, fastmath=False)
def _transition(lam: float, dt: float, sig2: float) -> tuple[float, float, float, float, float, float, float]:
    """A(dt) entries and Q(dt) = P∞ − A P∞ Aᵀ (symmetric: q00, q01, q11)."""
    e = math.exp(-lam * dt)
    a00 = e * (1.0 + lam * dt)
    a01 = e * dt
    a10 = -e * lam * lam * dt
    a11 = e * (1.0 - lam * dt)
    p0 = sig2
    p1 = lam * lam * sig2
    q00 = p0 - (a00 * a00 * p0 + a01 * a01 * p1)
    q01 = -(a00 * a10 * p0 + a01 * a11 * p1)
    q11 = p1 - (a10 * a10 * p0 + a11 * a11 * p1)
    return a00, a01, a10, a11, q00, q01, q11


@numba.njit(cache=True)
def filter_gp(
    t: np.ndarray, y: np.ndarray, log_sigma: float, log_ell: float, log_noise: float, horizon: float
) -> tuple[float, float, float, float, float, float]:
    """Log marginal likelihood, posterior mean/var of f at t[-1], mean/var of f at t[-1] + horizon,
    and the posterior mean of f' at t[-1] (the state's second component)."""
    sig2 = math.exp(2.0 * log_sigma)
    lam = math.sqrt(3.0) / math.exp(log_ell)
    r = math.exp(2.0 * log_noise)
    m0, m1 = 0.0, 0.0
    p00, p01, p11 = sig2, 0.0, lam * lam * sig2
    ll = 0.0
    n = t.shape[0]
    for k in range(n):
        if k > 0:
            a00, a01, a10, a11, q00, q01, q11 = _transition(lam, t[k] - t[k - 1], sig2)
            n0 = a00 * m0 + a01 * m1
            n1 = a10 * m0 + a11 * m1
            m0, m1 = n0, n1
            # P <- A P Aᵀ + Q
            b00 = a00 * p00 + a01 * p01
            b01 = a00 * p01 + a01 * p11
            b10 = a10 * p00 + a11 * p01
            b11 = a10 * p01 + a11 * p11
            p00 = b00 * a00 + b01 * a01 + q00
            p01 = b00 * a10 + b01 * a11 + q01
            p11 = b10 * a10 + b11 * a11 + q11
        s = p00 + r
        v = y[k] - m0
        ll -= 0.5 * (LOG_2PI + math.log(s) + v * v / s)
        k0 = p00 / s
        k1 = p01 / s
        m0 += k0 * v
        m1 += k1 * v
        p11 -= k1 * k1 * s
        p01 -= k0 * k1 * s
        p00 -= k0 * k0 * s
    mean_now, var_now = m0, p00
    a00, a01, a10, a11, q00, q01, q11 = _transition(lam, horizon, sig2)
    mean_h = a00 * m0 + a01 * m1
    b00 = a00 * p00 + a01 * p01
    b01 = a00 * p01 + a01 * p11
    var_h = b00 * a00 + b01 * a01 + q00
    return ll, mean_now, var_now, mean_h, var_h, m1


@numba.njit(cache=True)
def _loglik(t: np.ndarray, y: np.ndarray, th: np.ndarray) -> float:
    return filter_gp(t, y, th[0], th[1], th[2], 0.0)[0]


@numba.njit(cache=True)
def _grad(
    t: np.ndarray, y: np.ndarray, th: np.ndarray, lo: np.ndarray, hi: np.ndarray, step: float
) -> np.ndarray:
    g = np.empty(3)
    for i in range(3):
        up = th.copy()
        dn = th.copy()
        up[i] = min(th[i] + step, hi[i])
        dn[i] = max(th[i] - step, lo[i])
        g[i] = (_loglik(t, y, up) - _loglik(t, y, dn)) / (up[i] - dn[i])
    return g


@numba.njit(cache=True)
def maximise(
    t: np.ndarray,
    y: np.ndarray,
    theta0: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    max_iter: int,
    gtol: float,
) -> tuple[np.ndarray, float, int]:
    """Bounded BFGS ascent on the log marginal likelihood from ``theta0`` (projected steps)."""
    th = np.minimum(np.maximum(theta0.copy(), lo), hi)
    f = _loglik(t, y, th)
    g = _grad(t, y, th, lo, hi, 1e-5)
    hinv = np.eye(3) * 0.1
    evals = 7
    for _ in range(max_iter):
        # components pinned at a bound with the gradient pushing outward do not move
        free = np.ones(3)
        for i in range(3):
            if (th[i] <= lo[i] and g[i] < 0) or (th[i] >= hi[i] and g[i] > 0):
                free[i] = 0.0
        gf = g * free
        if math.sqrt(np.sum(gf * gf)) < gtol:
            break
        d = hinv @ gf * free
        if np.dot(d, gf) <= 0:  # not an ascent direction: restart from the gradient
            hinv = np.eye(3) * 0.1
            d = 0.1 * gf
        alpha = 1.0
        accepted = False
        for _ls in range(20):
            cand = np.minimum(np.maximum(th + alpha * d, lo), hi)
            fc = _loglik(t, y, cand)
            evals += 1
            if fc >= f + 1e-4 * alpha * np.dot(gf, d) or fc > f + 1e-12:
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            break
        gc = _grad(t, y, cand, lo, hi, 1e-5)
        evals += 6
        s = cand - th
        yv = -(gc - g)  # ascent: BFGS on the negative log-likelihood
        sy = np.dot(s, yv)
        if sy > 1e-12:
            rho = 1.0 / sy
            eye = np.eye(3)
            hinv = (eye - rho * np.outer(s, yv)) @ hinv @ (eye - rho * np.outer(yv, s)) + rho * np.outer(s, s)
        improvement = fc - f
        th, f, g = cand, fc, gc
        if improvement < 1e-9:
            break
    return th, f, evals


@numba.njit(cache=True)
def fit_predict_batch(
    t: np.ndarray,
    ys: np.ndarray,
    thetas: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    horizon: float,
    max_iter: int,
    gtol: float,
    out: np.ndarray,
) -> None:
    """For each row of ``ys``: refit θ from ``thetas[i]`` (updated in place), then filter.

    ``out[i]`` = (loglik, mean at t[-1], var at t[-1], mean at t[-1]+horizon, var there, evals,
    mean of the derivative at t[-1]).
    """
    for i in range(ys.shape[0]):
        th, _f, evals = maximise(t, ys[i], thetas[i], lo, hi, max_iter, gtol)
        thetas[i, :] = th
        ll, mn, vn, mh, vh, slope = filter_gp(t, ys[i], th[0], th[1], th[2], horizon)
        out[i, 0] = ll
        out[i, 1] = mn
        out[i, 2] = vn
        out[i, 3] = mh
        out[i, 4] = vh
        out[i, 5] = evals
        out[i, 6] = slope

"""Exact O(n) Matérn-3/2 GP regression as a 2-state linear SDE (Kalman filter), compiled with numba.

A GP with kernel k(τ) = σ²(1 + √3|τ|/l)·exp(−√3|τ|/l) is exactly the stationary solution of
dx = F x dt + L dW with x = (f, f'), F = [[0, 1], [−λ², −2λ]], λ = √3/l, P∞ = diag(σ², λ²σ²).
For any (uneven) input times, filtering the observations y_k = f(t_k) + ε_k, ε ~ N(0, σn²) gives
the exact log marginal likelihood (eq. 5) as the sum of the innovations' log densities, and the
exact posterior of f at the last input and at any later time — all a prediction needs — in O(n)
instead of O(n³). This is the hot path: hyperparameters are refit every tick for many GPs, so
the filter, its exact gradient (forward sensitivities through the recursion) and a bounded
BFGS run compiled, batched over GPs.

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


@numba.njit(cache=True, fastmath=True, inline="always")
def _axat(
    a00: float, a01: float, a10: float, a11: float, x00: float, x01: float, x11: float
) -> tuple[float, float, float]:
    """A X Aᵀ for a symmetric X, as (00, 01, 11)."""
    u0 = a00 * x00 + a01 * x01
    u1 = a00 * x01 + a01 * x11
    w0 = a10 * x00 + a11 * x01
    w1 = a10 * x01 + a11 * x11
    return a00 * u0 + a01 * u1, a10 * u0 + a11 * u1, a10 * w0 + a11 * w1


@numba.njit(cache=True, fastmath=True, inline="always")
def _sym_dapa(
    d00: float,
    d01: float,
    d10: float,
    d11: float,
    a00: float,
    a01: float,
    a10: float,
    a11: float,
    p00: float,
    p01: float,
    p11: float,
) -> tuple[float, float, float]:
    """dA P Aᵀ + A P dAᵀ for a symmetric P, as (00, 01, 11)."""
    c00 = p00 * a00 + p01 * a01
    c01 = p00 * a10 + p01 * a11
    c10 = p01 * a00 + p11 * a01
    c11 = p01 * a10 + p11 * a11
    b00 = d00 * c00 + d01 * c10
    b01 = d00 * c01 + d01 * c11
    b10 = d10 * c00 + d11 * c10
    b11 = d10 * c01 + d11 * c11
    return 2.0 * b00, b01 + b10, 2.0 * b11


@numba.njit(cache=True, fastmath=True, inline="always")
def _update_sensitivity(
    v: float,
    s: float,
    inv: float,
    k0: float,
    k1: float,
    p00: float,
    p01: float,
    ds: float,
    dm0: float,
    dm1: float,
    dp00: float,
    dp01: float,
    dp11: float,
) -> tuple[float, float, float, float, float, float]:
    """One parameter's share of a measurement update: d loglik and the new d(m0, m1, p00, p01, p11).

    ``ds`` is that parameter's derivative of the innovation variance s = p00 + σn².
    """
    dv = -dm0
    dll = -0.5 * (ds * inv + 2.0 * v * dv * inv - v * v * ds * inv * inv)
    dk0 = dp00 * inv - p00 * ds * inv * inv
    dk1 = dp01 * inv - p01 * ds * inv * inv
    return (
        dll,
        dm0 + dk0 * v + k0 * dv,
        dm1 + dk1 * v + k1 * dv,
        dp00 - (2.0 * k0 * dk0 * s + k0 * k0 * ds),
        dp01 - ((dk0 * k1 + k0 * dk1) * s + k0 * k1 * ds),
        dp11 - (2.0 * k1 * dk1 * s + k1 * k1 * ds),
    )


@numba.njit(cache=True)
def loglik_grad(t: np.ndarray, y: np.ndarray, th: np.ndarray) -> tuple[float, np.ndarray]:
    """Log marginal likelihood and its exact gradient in θ (see ``loglik_grad_into``)."""
    g = np.empty(3)
    return loglik_grad_into(t, y, th, g), g


@numba.njit(cache=True, fastmath=True)
def loglik_grad_into(t: np.ndarray, y: np.ndarray, th: np.ndarray, g: np.ndarray) -> float:
    """Log marginal likelihood, its exact gradient in θ written to ``g`` (forward sensitivities).

    Only the l and σn sensitivities are propagated: scaling σ² and σn² together by c scales K by
    c, so ∂/∂log σ + ∂/∂log σn = −n + yᵀK⁻¹y, and yᵀK⁻¹y is the sum of the innovations' v²/s.
    Written out in scalars (suffix 1: d/dlog l, suffix 2: d/dlog σn). Per step the costly parts
    are the exponential of the transition and the log of the innovation variance, so: the
    transition is reused while the time step repeats (to 1e-10 s, the float noise of differenced
    stamps), Q(dt) and its derivative are closed forms in u = λ·dt, and log det K is summed as the
    log of products of 8 innovation variances (each within [σn², σ² + σn²]: no under/overflow).
    """
    sig2 = math.exp(2.0 * th[0])
    lam = math.sqrt(3.0) / math.exp(th[1])
    r = math.exp(2.0 * th[2])
    pinf0, pinf1 = sig2, lam * lam * sig2
    dpinf1 = -2.0 * lam * lam * sig2  # d P∞[1,1] / dlog l (P∞[0,0] does not depend on l)
    m0 = m1 = 0.0
    p00, p01, p11 = pinf0, 0.0, pinf1
    a1 = b1 = c1 = e1 = 0.0  # d(m0, m1, p00, p01)/dlog l
    f1 = dpinf1  # d p11 / dlog l
    a2 = b2 = c2 = e2 = f2 = 0.0  # the same for log σn
    ll = quad = g1 = g2 = log_det = 0.0
    prod_s = 1.0
    prev_dt = -1.0
    a00 = a01 = a10 = a11 = d00 = d01 = d10 = d11 = 0.0
    q00 = q01 = q11 = dq00 = dq01 = dq11 = 0.0
    for k in range(t.shape[0]):
        if k > 0:
            dt = t[k] - t[k - 1]
            if abs(dt - prev_dt) > 1e-10:
                prev_dt = dt
                u = lam * dt
                e = math.exp(-u)
                a00 = e * (1.0 + u)
                a01 = e * dt
                a10 = -e * lam * u
                a11 = e * (1.0 - u)
                # dA/dlog l = dA/dλ · (−λ)
                d00 = e * u * u
                d01 = e * u * dt
                d10 = -e * lam * u * (u - 2.0)
                d11 = e * u * (2.0 - u)
                # Q = P∞ − A P∞ Aᵀ and its derivative in closed form (u = λ·dt)
                ee = e * e
                q00 = sig2 * (1.0 - ee * (1.0 + 2.0 * u + 2.0 * u * u))
                q01 = 2.0 * sig2 * lam * u * u * ee
                w11 = 1.0 - ee * (1.0 - 2.0 * u + 2.0 * u * u)
                q11 = pinf1 * w11
                dq00 = -4.0 * sig2 * ee * u * u * u
                dq01 = 2.0 * sig2 * lam * ee * u * u * (2.0 * u - 3.0)
                dq11 = -pinf1 * (2.0 * w11 + 4.0 * u * ee * (1.0 - u) * (1.0 - u))
            # sensitivities first (they need the pre-step m and P)
            s00, s01, s11 = _sym_dapa(d00, d01, d10, d11, a00, a01, a10, a11, p00, p01, p11)
            u00, u01, u11 = _axat(a00, a01, a10, a11, c1, e1, f1)
            a1, b1 = d00 * m0 + d01 * m1 + a00 * a1 + a01 * b1, d10 * m0 + d11 * m1 + a10 * a1 + a11 * b1
            c1, e1, f1 = s00 + u00 + dq00, s01 + u01 + dq01, s11 + u11 + dq11
            c2, e2, f2 = _axat(a00, a01, a10, a11, c2, e2, f2)
            a2, b2 = a00 * a2 + a01 * b2, a10 * a2 + a11 * b2
            n00, n01, n11 = _axat(a00, a01, a10, a11, p00, p01, p11)
            m0, m1 = a00 * m0 + a01 * m1, a10 * m0 + a11 * m1
            p00, p01, p11 = n00 + q00, n01 + q01, n11 + q11
        s = p00 + r
        inv = 1.0 / s
        v = y[k] - m0
        prod_s *= s
        if k % 8 == 7:
            log_det += math.log(prod_s)
            prod_s = 1.0
        quad += v * v * inv
        k0 = p00 * inv
        k1 = p01 * inv
        dll, a1, b1, c1, e1, f1 = _update_sensitivity(v, s, inv, k0, k1, p00, p01, c1, a1, b1, c1, e1, f1)
        g1 += dll
        dll, a2, b2, c2, e2, f2 = _update_sensitivity(
            v, s, inv, k0, k1, p00, p01, c2 + 2.0 * r, a2, b2, c2, e2, f2
        )
        g2 += dll
        m0 += k0 * v
        m1 += k1 * v
        p11 -= k1 * k1 * s
        p01 -= k0 * k1 * s
        p00 -= k0 * k0 * s
    log_det += math.log(prod_s)
    ll = -0.5 * (t.shape[0] * LOG_2PI + log_det + quad)
    g[1], g[2] = g1, g2
    g[0] = quad - t.shape[0] - g2
    return ll


@numba.njit(cache=True)
def maximise(
    t: np.ndarray,
    y: np.ndarray,
    theta0: np.ndarray,
    hinv0: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    max_iter: int,
    gtol: float,
) -> tuple[np.ndarray, float, int, np.ndarray]:
    """Bounded BFGS ascent on the log marginal likelihood from ``theta0``; see ``maximise_into``."""
    th = theta0.copy()
    hinv = hinv0.copy()
    f, evals = maximise_into(t, y, th, hinv, lo, hi, max_iter, gtol, np.empty((6, 3)))
    return th, f, evals, hinv


@numba.njit(cache=True)
def maximise_into(
    t: np.ndarray,
    y: np.ndarray,
    th: np.ndarray,
    hinv: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    max_iter: int,
    gtol: float,
    work: np.ndarray,
) -> tuple[float, int]:
    """Bounded BFGS ascent (projected steps) on the log marginal likelihood, in place.

    ``th`` is the start and ends at the optimum found; ``hinv`` is the starting inverse-Hessian
    estimate (the previous tick's, so a warm start also keeps its curvature) and ends updated.
    Each trial point is evaluated with its gradient in one pass; ``evals`` counts those passes.
    Allocation-free (``work``: six 3-vectors): this loop runs hundreds of times per tick.
    Returns the log-likelihood reached and evals.
    """
    g, gc, cand, d, hy, free = work[0], work[1], work[2], work[3], work[4], work[5]
    for i in range(3):
        th[i] = min(max(th[i], lo[i]), hi[i])
    f = loglik_grad_into(t, y, th, g)
    evals = 1
    for _ in range(max_iter):
        # components pinned at a bound with the gradient pushing outward do not move
        gnorm2 = 0.0
        for i in range(3):
            pinned = (th[i] <= lo[i] and g[i] < 0) or (th[i] >= hi[i] and g[i] > 0)
            free[i] = 0.0 if pinned else 1.0
            cand[i] = free[i] * g[i]  # cand holds the free gradient until the line search
            gnorm2 += cand[i] * cand[i]
        if math.sqrt(gnorm2) < gtol:
            break
        slope = 0.0
        for i in range(3):
            d[i] = 0.0
            for j in range(3):
                d[i] += hinv[i, j] * cand[j]
            d[i] *= free[i]
            slope += d[i] * cand[i]
        if slope <= 0:  # not an ascent direction: restart from the gradient
            for i in range(3):
                for j in range(3):
                    hinv[i, j] = 0.1 if i == j else 0.0
                d[i] = 0.1 * cand[i]
            slope = 0.1 * gnorm2
        alpha = 1.0
        accepted = False
        fc = f
        for _ls in range(20):
            for i in range(3):
                cand[i] = min(max(th[i] + alpha * d[i], lo[i]), hi[i])
            fc = loglik_grad_into(t, y, cand, gc)
            evals += 1
            if fc >= f + 1e-4 * alpha * slope or fc > f + 1e-12:
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            break
        # BFGS on the negative log-likelihood: s = step, yv = -(gc - g);
        # H' = H − ρ(s (Hy)ᵀ + (Hy) sᵀ) + (ρ² yᵀHy + ρ) s sᵀ
        sy = 0.0
        for i in range(3):
            d[i] = cand[i] - th[i]  # d now holds the step s
            sy -= d[i] * (gc[i] - g[i])
        if sy > 1e-12:
            rho = 1.0 / sy
            yhy = 0.0
            for i in range(3):
                hy[i] = 0.0
                for j in range(3):
                    hy[i] -= hinv[i, j] * (gc[j] - g[j])
            for i in range(3):
                yhy -= (gc[i] - g[i]) * hy[i]
            c = rho * rho * yhy + rho
            for i in range(3):
                for j in range(3):
                    hinv[i, j] += -rho * (d[i] * hy[j] + hy[i] * d[j]) + c * d[i] * d[j]
        improvement = fc - f
        for i in range(3):
            th[i] = cand[i]
            g[i] = gc[i]
        f = fc
        if improvement < 1e-9:
            break
    return f, evals


@numba.njit(cache=True, nogil=True)  # Zenoh's threads keep receiving during a batch
def fit_predict(
    t_flat: np.ndarray,
    y_flat: np.ndarray,
    t_offsets: np.ndarray,
    y_offsets: np.ndarray,
    gps_per_window: int,
    thetas: np.ndarray,
    hinvs: np.ndarray,
    ticks: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    horizons: np.ndarray,
    max_iter: int,
    gtol: float,
    restarts: np.ndarray,
    restart_every: int,
    out: np.ndarray,
) -> None:
    """Refit and predict any number of GPs in one call.

    GP i fits ``y_flat[y_offsets[i]:y_offsets[i+1]]`` at the times of window
    i // gps_per_window, ``t_flat[t_offsets[w]:t_offsets[w+1]]`` (a window's GPs share its times).

    θ and the inverse-Hessian estimate of each GP are warm-started from ``thetas[i]`` and
    ``hinvs[i]`` and updated in place; ``ticks[w]`` counts window w's fits so far. Warm starts
    track the optimum as the window slides but can sit in a poorer local optimum, so every
    ``restart_every`` ticks each GP also climbs from one of ``restarts`` and keeps the better
    result. ``out[i]`` = (loglik, mean at its last input,
    var there, mean at last input + horizons[w], var there, evaluations, derivative mean at its
    last input).
    """
    n_gps, n_windows = y_offsets.shape[0] - 1, t_offsets.shape[0] - 1
    # numba does not check bounds: a mis-sized argument would read past an array, so check here
    if n_gps != n_windows * gps_per_window:
        raise ValueError("y_offsets must hold gps_per_window GPs per window of t_offsets")
    if thetas.shape[0] != n_gps or hinvs.shape[0] != n_gps or out.shape[0] != n_gps:
        raise ValueError("thetas, hinvs and out need one row per GP")
    if ticks.shape[0] != n_windows or horizons.shape[0] != n_windows:
        raise ValueError("ticks and horizons need one entry per window")
    work = np.empty((6, 3))
    th2 = np.empty(3)
    hinv2 = np.empty((3, 3))
    for i in range(n_gps):
        w = i // gps_per_window
        t = t_flat[t_offsets[w] : t_offsets[w + 1]]
        y = y_flat[y_offsets[i] : y_offsets[i + 1]]
        th = thetas[i]  # views: updated in place
        hinv = hinvs[i]
        f, evals = maximise_into(t, y, th, hinv, lo, hi, max_iter, gtol, work)
        tick = ticks[w] + i % gps_per_window  # a window's GPs restart on different ticks
        if restart_every > 0 and tick % restart_every == 0:
            th2[:] = restarts[(tick // restart_every) % restarts.shape[0]]
            hinv2[:] = 0.0
            for j in range(3):
                hinv2[j, j] = 0.1
            f2, evals2 = maximise_into(t, y, th2, hinv2, lo, hi, max_iter, gtol, work)
            evals += evals2
            if f2 > f:
                f = f2
                th[:] = th2
                hinv[:] = hinv2
        ll, mn, vn, mh, vh, slope = filter_gp(t, y, th[0], th[1], th[2], horizons[w])
        out[i, 0] = ll
        out[i, 1] = mn
        out[i, 2] = vn
        out[i, 3] = mh
        out[i, 4] = vh
        out[i, 5] = evals
        out[i, 6] = slope

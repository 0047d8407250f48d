"""The GP models: exact against scikit-learn, gradients against finite differences, bad windows."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

from services.predictor.core import PredictorCore, make_model
from services.predictor.gp.models import (
    BasicGP,
    EnhancedGP,
    GPSettings,
    HodlrGP,
    dense_loglik_grad,
    dense_predict,
)
from services.predictor.gp.statespace import filter_gp, maximise

pytestmark = pytest.mark.unit
RNG = np.random.default_rng(7)


def window(n: int = 68, uneven: bool = False) -> tuple[np.ndarray, np.ndarray]:
    t = np.sort(RNG.uniform(-2.0, 0.0, n)) if uneven else np.arange(-n + 1, 1) / 34.0
    t = t - t[-1]
    y = 0.3 * np.sin(2 * t) + 0.1 + RNG.normal(0, 0.003, n)
    return t, y


def sklearn_gp(
    t: np.ndarray, y: np.ndarray, sigma: float, length: float, noise: float
) -> GaussianProcessRegressor:
    kernel = ConstantKernel(sigma**2) * Matern(length_scale=length, nu=1.5) + WhiteKernel(noise**2)
    return GaussianProcessRegressor(kernel, optimizer=None, alpha=1e-14).fit(t[:, None], y)


@pytest.mark.parametrize("uneven", [False, True])
@pytest.mark.parametrize(
    ("sigma", "length", "noise"), [(0.3, 0.5, 0.003), (1.0, 2.0, 0.01), (0.05, 0.1, 0.001)]
)
def test_fixed_hyperparameters_agree_with_sklearn(
    uneven: bool, sigma: float, length: float, noise: float
) -> None:
    t, y = window(uneven=uneven)
    ref = sklearn_gp(t, y, sigma, length, noise)
    ll_ref = ref.log_marginal_likelihood_value_
    mean_ref, std_ref = ref.predict(np.array([[0.0], [0.3]]), return_std=True)
    ll, mean_now, var_now, mean_h, var_h, _slope = filter_gp(
        t, y, np.log(sigma), np.log(length), np.log(noise), 0.3
    )
    assert ll == pytest.approx(ll_ref, rel=1e-6)
    assert mean_now == pytest.approx(mean_ref[0], rel=1e-6) and mean_h == pytest.approx(mean_ref[1], rel=1e-6)
    # sklearn's std includes the white noise; ours is of the latent f
    assert var_h + noise**2 == pytest.approx(std_ref[1] ** 2, rel=1e-6)
    assert var_now + noise**2 == pytest.approx(std_ref[0] ** 2, rel=1e-6)
    theta = np.log([sigma, length, noise])
    assert dense_loglik_grad(theta, t, y)[0] == pytest.approx(ll_ref, rel=1e-6)
    assert dense_predict(theta, t, y, 0.3)[0] == pytest.approx(mean_ref[1], rel=1e-6)


def test_tiny_known_posterior() -> None:
    """One observation y at t=0: mean k(h)/(k(0)+σn²)·y, variance σ² − k(h)²/(k(0)+σn²)."""
    sigma, length, noise, h, y = 0.5, 0.4, 0.1, 0.3, 0.2
    r = np.sqrt(3) * h / length
    k_h = sigma**2 * (1 + r) * np.exp(-r)
    _ll, _mn, _vn, mean_h, var_h, _slope = filter_gp(
        np.array([0.0]), np.array([y]), np.log(sigma), np.log(length), np.log(noise), h
    )
    assert mean_h == pytest.approx(k_h / (sigma**2 + noise**2) * y, rel=1e-12)
    assert var_h == pytest.approx(sigma**2 - k_h**2 / (sigma**2 + noise**2), rel=1e-12)


def test_likelihood_gradient_matches_finite_differences() -> None:
    t, y = window(uneven=True)
    theta = np.log([0.3, 0.5, 0.003])
    _, grad = dense_loglik_grad(theta, t, y)
    eps = 1e-6
    for i in range(3):
        step = eps * np.eye(3)[i]
        fd = (dense_loglik_grad(theta + step, t, y)[0] - dense_loglik_grad(theta - step, t, y)[0]) / (2 * eps)
        assert grad[i] == pytest.approx(fd, rel=1e-5)


def test_fit_reaches_the_converged_optimum() -> None:
    t, y = window()
    lo, hi = GPSettings().bounds()
    _, f_quick, _, _ = maximise(t, y, GPSettings().theta0(), np.eye(3) * 0.1, lo, hi, 30, 1e-3)
    best = max(
        maximise(t, y, np.log(np.array(s0)), np.eye(3) * 0.1, lo, hi, 500, 1e-8)[1]
        for s0 in ([0.1, 0.5, 0.003], [1.0, 2.0, 0.01], [0.01, 0.1, 0.001])
    )
    assert best - f_quick < 0.05


@pytest.mark.parametrize("model", [BasicGP, HodlrGP, EnhancedGP])
def test_models_agree_on_the_same_fit(model: type) -> None:
    t, y = window()
    x = np.column_stack([y, y * 0.5 + 0.2, -y])
    p = model().predict(t, x, None, 0.3)
    assert p.valid and all(np.isfinite(p.mean)) and all(v >= 0 for v in p.variance)
    if model is not EnhancedGP:
        ref = BasicGP().predict(t, x, None, 0.3)
        assert np.allclose(p.mean, ref.mean, atol=1e-5)


def test_egp_extrapolates_a_steady_reach() -> None:
    t = np.arange(-67, 1) / 34.0
    v = np.array([0.4, -0.3, 0.1])
    x = np.array([0.1, 0.2, 0.3]) + np.outer(t, v) + RNG.normal(0, 0.001, (68, 3))
    p = EnhancedGP().predict(t, x, np.tile(v, (68, 1)), 0.3)
    assert np.allclose(p.mean, x[-1] + v * 0.3, atol=0.01)
    hold_error = np.linalg.norm(x[-1] + v * 0.3 - x[-1])
    assert np.linalg.norm(np.array(p.mean) - (x[-1] + v * 0.3)) < 0.1 * hold_error


@pytest.mark.parametrize("name", ["egp", "basic", "holrd"])
def test_degenerate_windows_are_handled(name: str) -> None:
    core = PredictorCore(lambda: make_model(name), 2.0, 0.3)
    first = core.step("c", "s", 0, 0.0, (0.5, 0.5, 0.5), None)
    assert not first.valid and first.mean == (0.5, 0.5, 0.5)  # too short to fit: hold
    for k in range(1, 80):  # a hand exactly at rest, then a dropout of 0.5 s
        t = k / 34 if k < 60 else k / 34 + 0.5
        p = core.step("c", "s", 0, t, (0.5, 0.5, 0.5), None)
        assert all(np.isfinite(p.mean)) and all(np.isfinite(p.variance))
    assert np.allclose(p.mean, (0.5, 0.5, 0.5), atol=1e-3)


def test_each_cell_has_its_own_model_state() -> None:
    core = PredictorCore(lambda: make_model("egp"), 2.0, 0.3)
    for k in range(10):
        core.step("a", "s", 0, k / 34, (0.1 * k, 0.0, 0.0), None)
        core.step("b", "s", 0, k / 34, (0.0, 0.0, 0.0), None)
    assert core._tracks["a"].model is not core._tracks["b"].model


@pytest.mark.parametrize("name", ["cgp", "egp"])
def test_a_batch_of_cells_gives_what_each_cell_gives_alone(name: str) -> None:
    """Cells of different window lengths (one starts later) fitted in one batch get exactly what
    each gets fitted alone: mean, variance and every hyperparameter."""
    from services.predictor.core import WindowSample

    batched = PredictorCore(lambda: make_model(name), 2.0, 0.3)
    alone = {c: PredictorCore(lambda: make_model(name), 2.0, 0.3) for c in ("a", "b", "c")}
    for k in range(90):
        t = k / 34
        samples = [
            WindowSample("a", "s", 0, t, (0.3 * t, 0.1, 0.0), None),
            WindowSample("b", "s", 0, t, (0.0, -0.2 * t, 0.5 + 0.1 * np.sin(3 * t)), None),
        ] + ([WindowSample("c", "s", 0, t, (0.2 * np.cos(t), 0.0, 0.1 * t), None)] if k >= 30 else [])
        together = batched.step_batch(samples)
        for s, p in zip(samples, together, strict=True):
            q = alone[s.cell].step(s.cell, s.session, s.trial, s.t, s.hand, s.velocity)
            assert not isinstance(p, Exception)
            assert p.valid == q.valid
            assert p.mean == pytest.approx(q.mean, abs=1e-12)
            assert p.variance == pytest.approx(q.variance, abs=1e-12)
            assert p.hyperparameters == pytest.approx(q.hyperparameters, rel=1e-12)


def test_mis_sized_batch_arguments_are_refused() -> None:
    """The compiled batch does not check bounds itself: fit_predict refuses mis-sized inputs."""
    from services.predictor.gp.statespace import fit_predict

    t = np.arange(10) / 34.0
    lo, hi = GPSettings().bounds()
    offsets_t = np.array([0, 10])
    offsets_y = np.array([0, 10, 20, 30])  # one window, three GPs
    args = (np.tile(np.sin(t), 3), offsets_t, offsets_y, 3, np.zeros((3, 3)), np.tile(np.eye(3), (3, 1, 1)))
    with pytest.raises(ValueError, match="horizons"):
        fit_predict(
            t,
            *args,
            np.zeros(1, np.int64),
            lo,
            hi,
            np.full(3, 0.3),
            30,
            1e-2,
            np.zeros((1, 3)),
            8,
            np.zeros((3, 7)),
        )


def test_two_frames_of_one_cell_in_a_batch_are_fitted_in_order() -> None:
    from services.predictor.core import InputError, WindowSample

    core = PredictorCore(lambda: make_model("cgp"), 2.0, 0.3)
    out = core.step_batch(
        [WindowSample("a", "s", 0, k / 34, (k * 0.01, 0.0, 0.0), None) for k in range(10)]
        + [WindowSample("a", "s", 0, 0.0, (0.0, 0.0, 0.0), None)]
    )
    assert len(out) == 11 and isinstance(out[-1], InputError)


@pytest.mark.parametrize("theta", [(0.3, 0.5, 0.003), (1.0, 2.0, 0.01), (0.05, 0.1, 0.02)])
def test_state_space_gradient_is_the_dense_gradient(theta: tuple[float, float, float]) -> None:
    from services.predictor.gp.statespace import loglik_grad

    t, y = window(uneven=True)
    th = np.log(np.array(theta))
    ll, grad = loglik_grad(t, y, th)
    ll_dense, grad_dense = dense_loglik_grad(th, t, y)
    assert ll == pytest.approx(ll_dense, rel=1e-9)
    assert grad == pytest.approx(grad_dense, rel=1e-7, abs=1e-7)

"""Adaptive step timing: the Eq. 14 fit (own Levenberg-Marquardt) on synthetic swings."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from common import lip
from services.reference.step_timing import StepTimeFit

T_TRUE, ZCL_TRUE = 0.25, 0.06
SWING_ON = 0.007


def synthetic_swing(seed: int, t_ssp=T_TRUE, z_cl=ZCL_TRUE, noise=0.001, dt=0.001):
    rng = np.random.default_rng(seed)
    ts = np.arange(0.0, t_ssp, dt)
    z = np.array([lip.swing_z(t, t_ssp, z_cl) for t in ts]) + rng.normal(0.0, noise, ts.size)
    return ts, z


def fit_as_the_core_does(ts, z, prior=(0.3, 0.05), upto=1.0, refit_every=5, min_samples=20):
    """Detection at 7 mm, samples from there, refits every few samples; returns fits by frac."""
    i0 = int(np.argmax(z > SWING_ON))
    fit = StepTimeFit(0.0, *prior)
    fit.begin(z[i0], *prior)
    t_det = ts[i0]
    history = {}
    for i in range(i0, ts.size):
        if ts[i] > upto * ts[-1] + 1e-12:
            break
        fit.add(ts[i] - t_det, z[i])
        if fit.n >= min_samples and (fit.n - 1) % refit_every == 0:
            fit.refit()
        if fit.fit is not None:
            history[round(ts[i] / T_TRUE, 3)] = (fit.fit.t_ssp, fit.fit.z_cl)
    return fit, history


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("prior", [(0.3, 0.05), (0.2, 0.08), (0.25, 0.06)])
def test_fit_recovers_t_ssp_and_z_cl_within_5_percent_from_60_percent_of_the_swing(seed, prior):
    ts, z = synthetic_swing(seed)
    fit, _ = fit_as_the_core_does(ts, z, prior=prior, upto=0.6)
    assert fit.fit is not None
    assert fit.fit.t_ssp == pytest.approx(T_TRUE, rel=0.05)
    assert fit.fit.z_cl == pytest.approx(ZCL_TRUE, rel=0.05)
    assert fit.fit.rms < 0.002  # about the 1 mm noise


@pytest.mark.parametrize("t_ssp, z_cl", [(0.35, 0.04), (0.2, 0.1), (0.5, 0.05)])
def test_fit_tracks_other_gaits(t_ssp, z_cl):
    ts, z = synthetic_swing(11, t_ssp, z_cl)
    i0 = int(np.argmax(z > SWING_ON))
    fit = StepTimeFit(0.0, 0.25, 0.06)
    fit.begin(z[i0], 0.25, 0.06)
    for i in range(i0, int(0.6 * ts.size)):
        fit.add(ts[i] - ts[i0], z[i])
        if fit.n >= 20 and fit.n % 5 == 0:
            fit.refit()
    assert fit.fit.t_ssp == pytest.approx(t_ssp, rel=0.05)
    assert fit.fit.z_cl == pytest.approx(z_cl, rel=0.05)


def test_fit_error_falls_as_the_step_goes_on():
    fractions = (0.4, 0.6, 0.8, 0.95)
    errors = np.zeros((20, len(fractions)))
    for seed in range(20):
        ts, z = synthetic_swing(100 + seed)
        _, hist = fit_as_the_core_does(ts, z, prior=(0.3, 0.05))
        for j, f in enumerate(fractions):
            t_est, _ = hist[min(hist, key=lambda q, f=f: abs(q - f))]
            errors[seed, j] = abs(t_est / T_TRUE - 1.0)
    mean = errors.mean(axis=0)
    assert np.all(np.diff(mean) < 0), mean
    assert mean[-1] < 0.01


def test_own_lm_agrees_with_scipy_least_squares_lm():
    ts, z = synthetic_swing(5)
    i0 = int(np.argmax(z > SWING_ON))
    t = ts[i0 : int(0.7 * ts.size)] - ts[i0]
    zz = z[i0 : int(0.7 * ts.size)]
    fit = StepTimeFit(0.0, 0.25, 0.06, lm_iterations=50, prior_weight_t=0.0, prior_weight_z=0.0)
    fit.begin(zz[0], 0.25, 0.06)
    for a, b in zip(t, zz, strict=True):
        fit.add(a, b)
    ours = fit.refit()

    def residual(p):
        return StepTimeFit.model(t, p) - zz

    ref = least_squares(residual, fit_start(zz[0]), method="lm")
    assert ours.t0 == pytest.approx(ref.x[0], abs=1e-5)
    assert ours.t_ssp == pytest.approx(ref.x[1], abs=1e-5)
    assert ours.z_cl == pytest.approx(ref.x[2], abs=1e-5)


def fit_start(z_detect):
    from services.reference.step_timing import swing_z_start

    return np.array([swing_z_start(z_detect, 0.25, 0.06), 0.25, 0.06])


def test_predicted_touchdown_is_the_4mm_crossing():
    ts = np.arange(0.0, T_TRUE, 0.001)
    z = np.array([lip.swing_z(t, T_TRUE, ZCL_TRUE) for t in ts])
    fit, _ = fit_as_the_core_does(ts, z, prior=(0.25, 0.06), upto=0.7)
    t_up, t_down = lip.swing_crossing_times(T_TRUE, ZCL_TRUE, SWING_ON, 0.004)
    i0 = int(np.argmax(z > SWING_ON))
    assert fit.predicted_touchdown(0.004) + ts[i0] == pytest.approx(t_down, abs=1e-4)
    assert ts[i0] == pytest.approx(t_up, abs=0.001)


def test_fit_refuses_to_leave_its_bounds_on_garbage():
    rng = np.random.default_rng(0)
    fit = StepTimeFit(0.0, 0.25, 0.06)
    fit.begin(0.008, 0.25, 0.06)
    for i in range(200):
        fit.add(i * 0.001, rng.uniform(0.0, 1.0))
        if i % 5 == 0 and i >= 20:
            fit.refit()
    assert 0.08 <= fit.fit.t_ssp <= 1.5 and 0.01 <= fit.fit.z_cl <= 0.3
    assert np.isfinite(fit.predicted_touchdown(0.004))


def test_marquardt_step_solves_the_damped_normal_equations_as_numpy_does():
    from services.reference.step_timing import _solve_marquardt

    rng = np.random.default_rng(1)
    for _ in range(200):
        J = rng.normal(size=(3, 50)) * rng.uniform(0.01, 10.0, size=(3, 1))
        JtJ, g, lam = J @ J.T, rng.normal(size=3), 10.0 ** rng.uniform(-9, 2)
        H = JtJ + lam * np.diag(np.diag(JtJ) + 1e-12)
        step = _solve_marquardt(JtJ.tolist(), g.tolist(), lam)
        np.testing.assert_allclose(step, np.linalg.solve(H, -g), rtol=1e-9, atol=1e-12)
    assert _solve_marquardt([[0.0] * 3] * 3, [1.0, 2.0, 3.0], 0.0) is None  # singular

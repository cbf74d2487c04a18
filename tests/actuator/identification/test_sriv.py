"""SRIV estimation (actuator.identification.sriv).

Oracles: noise-free data from known systems (first-order closed form; the simulator against the
exact ZOH coefficients of `discrete_tf`), Monte-Carlo over seeded noise for bias and covariance,
and the roots of the stabilised denominator.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from actuator.identification.perturbation import run_test
from actuator.identification.signals import band_limited_noise
from actuator.identification.sriv import _stabilise, arx, sriv
from actuator.model.params import REFERENCE, PhysicalParams
from actuator.model.simulate import simulate
from actuator.model.statespace import discrete_tf, electromechanical_ss

OTHER = PhysicalParams(R=2.0, L=3e-3, D=1e-3, J=5e-4, Kt=0.1, Ke=0.1)


def _true_theta(p: PhysicalParams, dt: float = 1e-3) -> np.ndarray:
    A, B = electromechanical_ss(p)
    return discrete_tf(A, B, dt).theta


@cache
def _monte_carlo(n_seeds: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SRIV errors, ARX errors and SRIV reported std over seeded reference tests."""
    true = _true_theta(REFERENCE)
    e_sriv, e_arx, std = [], [], []
    for seed in range(n_seeds):
        traj = run_test(REFERENCE, seed=seed)
        y = np.vstack([traj.i, traj.w])
        r = sriv(traj.u, y)
        e_sriv.append(r.theta - true)
        e_arx.append(arx(traj.u, y).theta - true)
        std.append(np.sqrt(np.diag(r.covariance)))
    return np.array(e_sriv), np.array(e_arx), np.array(std)


def test_first_order_noise_free_is_recovered_exactly(rng: np.random.Generator) -> None:
    u = rng.standard_normal(500)
    y = signal.lfilter([0.0, 0.5], [1.0, -0.8], u)
    r = sriv(u, y[None, :], na=1, nb=1)
    assert_allclose(r.theta, [-0.8, 0.5], rtol=0, atol=1e-9)
    assert r.a.shape == (1,) and r.b.shape == (1, 1)
    assert r.converged


def test_docstring_example() -> None:
    u = np.random.default_rng(0).standard_normal(500)
    y = signal.lfilter([0, 0.5], [1, -0.8], u)
    r = sriv(u, y[None, :], na=1, nb=1)
    assert np.round(r.theta, 9).tolist() == [-0.8, 0.5]


def test_first_order_with_delay_two() -> None:
    u = np.random.default_rng(1).standard_normal(400)
    y = signal.lfilter([0.0, 0.0, 0.3], [1.0, -0.6], u)
    r = sriv(u, y, na=1, nb=1, nk=2)
    assert_allclose(r.theta, [-0.6, 0.3], rtol=0, atol=1e-9)


@pytest.mark.parametrize(("p", "rtol"), [(REFERENCE, 1e-8), (OTHER, 1e-6)])
def test_two_output_noise_free_recovers_the_zoh_coefficients(p: PhysicalParams, rtol: float) -> None:
    # Without noise the output weights 1/s_j^2 come from rounding-level residuals (~1e-25) and the
    # IV information matrix of OTHER (discrete pole 0.988) has a condition number ~1e8: the
    # 1e-15 rounding of the data becomes ~1e-7 in theta. The reference is well conditioned (~1e4).
    u = band_limited_noise(3000, 1000.0, 100.0, 1.0, seed=4, offset=1.0)
    traj = simulate(p, u, 1000.0)
    r = sriv(traj.u, np.vstack([traj.i_true, traj.w_true]))
    assert_allclose(r.theta, _true_theta(p), rtol=rtol, atol=0)
    assert r.converged


@pytest.mark.parametrize("p", [REFERENCE, OTHER])
def test_two_output_tiny_noise_error_is_within_the_reported_std(p: PhysicalParams) -> None:
    # Noise of 1e-9 of each output's peak: the error of every coefficient is within 5 reported
    # standard deviations (and those are ~1e-10..1e-8 relative).
    u = band_limited_noise(3000, 1000.0, 100.0, 1.0, seed=4, offset=1.0)
    traj = simulate(p, u, 1000.0)
    y = np.vstack([traj.i_true, traj.w_true])
    scale = np.abs(y).max(axis=1, keepdims=True)
    y = y + 1e-9 * scale * np.random.default_rng(0).standard_normal(y.shape)
    r = sriv(traj.u, y)
    std = np.sqrt(np.diag(r.covariance))
    assert np.all(np.abs(r.theta - _true_theta(p)) < 5 * std)
    assert np.all(std < 1e-7 * np.abs(_true_theta(p)))


def test_arx_is_exact_without_noise() -> None:
    u = band_limited_noise(2000, 1000.0, 100.0, 1.0, seed=4, offset=1.0)
    traj = simulate(REFERENCE, u, 1000.0)
    r = arx(traj.u, np.vstack([traj.i_true, traj.w_true]))
    assert_allclose(r.theta, _true_theta(REFERENCE), rtol=1e-8, atol=1e-10)
    assert r.iterations == 0


def test_sriv_is_unbiased_where_arx_is_biased() -> None:
    # 20 seeded tests with the reference sensor noise. The mean error over N = 20 seeds has a
    # standard error s/sqrt(N); an unbiased estimator gives |mean| < 3 SE (|t_19| > 3 has
    # probability 0.007 per coefficient). ARX's equation error is correlated with its regressors:
    # its bias is tens of standard errors.
    e_sriv, e_arx, _ = _monte_carlo(30)
    n = 20
    for errors, name in ((e_sriv[:n], "sriv"), (e_arx[:n], "arx")):
        se = errors.std(axis=0, ddof=1) / np.sqrt(n)
        t = errors.mean(axis=0) / se
        if name == "sriv":
            assert np.all(np.abs(t) < 3.0), t
        else:
            assert np.max(np.abs(t)) > 10.0, t


def test_sriv_is_more_accurate_than_arx() -> None:
    e_sriv, e_arx, _ = _monte_carlo(30)
    rms_sriv = np.sqrt(np.mean(e_sriv**2, axis=0))
    rms_arx = np.sqrt(np.mean(e_arx**2, axis=0))
    assert np.all(rms_sriv < rms_arx)


def test_sriv_covariance_matches_the_monte_carlo_spread() -> None:
    # The sample std of 30 values has a relative standard error 1/sqrt(2 x 29) = 13 %:
    # 0.7..1.4 is about -2.3 .. +3 standard errors.
    e_sriv, _, std = _monte_carlo(30)
    ratio = e_sriv.std(axis=0, ddof=1) / std.mean(axis=0)
    assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio


def test_sriv_reports_convergence_on_noisy_data() -> None:
    traj = run_test(REFERENCE, seed=3)
    r = sriv(traj.u, np.vstack([traj.i, traj.w]))
    assert r.converged
    assert 1 <= r.iterations < 30
    # The residual variances are the sensor noise variances (0.05 A, 1 rad/s): 4000 samples give
    # the variance to ~2.2 % (one SE), so 10 % is ~4.5 SE.
    assert_allclose(r.noise_var, [0.05**2, 1.0**2], rtol=0.1)


def test_sriv_reports_non_convergence_when_iterations_run_out() -> None:
    traj = run_test(REFERENCE, seed=3)
    r = sriv(traj.u, np.vstack([traj.i, traj.w]), max_iter=1, tol=1e-300)
    assert r.iterations == 1
    assert not r.converged


def test_stabilise_reflects_real_roots_outside_the_unit_circle() -> None:
    a = np.poly([2.0, 0.5])[1:]  # roots 2 and 0.5
    out = _stabilise(a)
    assert_allclose(np.sort(np.roots(np.r_[1.0, out])), [0.5, 0.5], rtol=1e-9)


def test_stabilise_reflects_complex_roots_outside_the_unit_circle() -> None:
    r = 1.25 * np.exp(1j * 0.3)
    a = np.real(np.poly([r, np.conj(r)]))[1:]
    out = _stabilise(a)
    roots = np.roots(np.r_[1.0, out])
    assert_allclose(np.abs(roots), [0.8, 0.8], rtol=1e-9)
    assert_allclose(np.sort(np.abs(np.angle(roots))), [0.3, 0.3], rtol=1e-9)


def test_stabilise_third_order_reflects_only_the_unstable_root() -> None:
    a = np.poly([1.6, 0.5, -0.2])[1:]
    out = _stabilise(a)
    assert_allclose(np.sort(np.roots(np.r_[1.0, out]).real), [-0.2, 0.5, 0.625], rtol=1e-9)


def test_stabilise_leaves_a_stable_denominator_alone() -> None:
    a = np.poly([0.9, -0.3])[1:]
    assert_allclose(_stabilise(a), a, rtol=0, atol=0)
    c = np.real(np.poly([0.95 * np.exp(0.2j), 0.95 * np.exp(-0.2j), 0.1]))[1:]
    assert_allclose(_stabilise(c), c, rtol=0, atol=0)


def test_sriv_estimate_is_stable_from_an_unstable_arx_start() -> None:
    # A plant with a pole at z = 1 (an integrator) and 1 % output noise: the ARX start has a root
    # just outside the unit circle; SRIV reflects it and returns a stable, converged model.
    u = band_limited_noise(2000, 1000.0, 50.0, 1.0, seed=2)
    y = signal.lfilter([0.0, 0.01, 0.005], np.poly([1.0, 0.5]), u)
    noisy = y + 0.01 * y.std() * np.random.default_rng(0).standard_normal(y.size)
    start = arx(u, noisy[None, :])
    assert np.max(np.abs(np.roots(np.r_[1.0, start.a]))) > 1.0
    r = sriv(u, noisy[None, :])
    assert np.all(np.abs(np.roots(np.r_[1.0, r.a])) < 1.0)
    assert r.converged


def test_sriv_with_missing_output_samples_stays_within_its_std() -> None:
    # 2 % of each output lost at random: the estimate moves by a fraction of its std from the
    # complete-data estimate, and arx leaves out the equations that touch a lost sample.
    tr = run_test(REFERENCE, seed=2)
    y = np.vstack([tr.i, tr.w])
    lossy = y.copy()
    rng = np.random.default_rng(2)
    for j in range(2):
        lossy[j, rng.random(y.shape[1]) < 0.02] = np.nan
    full, part = sriv(tr.u, y), sriv(tr.u, lossy)
    assert part.converged and np.all(np.isfinite(part.theta))
    std = np.sqrt(np.diag(full.covariance))
    assert np.all(np.abs(part.theta - full.theta) < 0.5 * std), (part.theta - full.theta) / std
    assert_allclose(part.noise_var, full.noise_var, rtol=0.1)
    start = arx(tr.u, lossy)
    assert np.all(np.isfinite(start.theta)) and np.all(np.isfinite(start.covariance))

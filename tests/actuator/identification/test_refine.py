"""Maximum-likelihood refinement on the identifiable set (actuator.identification.refine).

Oracles: central finite differences of `DiscreteTF.simulate` for the sensitivities, the optimum
reached from the truth for the perturbed start, and the Monte-Carlo spread over seeded noise for
the covariance.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from actuator.identification.perturbation import run_test
from actuator.identification.physics import identifiable_from_physical
from actuator.identification.refine import output_sensitivities, refine
from actuator.identification.signals import band_limited_noise
from actuator.model.params import REFERENCE, PhysicalParams
from actuator.model.statespace import DiscreteTF, discrete_tf, electromechanical_ss

OTHER = PhysicalParams(R=2.0, L=3e-3, D=1e-3, J=5e-4, Kt=0.1, Ke=0.1)
Q_TRUE = identifiable_from_physical(REFERENCE)


@pytest.mark.parametrize("p", [REFERENCE, OTHER])
def test_output_sensitivities_match_finite_differences(p: PhysicalParams) -> None:
    A, B = electromechanical_ss(p)
    d = discrete_tf(A, B, 1e-3)
    u = band_limited_noise(600, 1000.0, 100.0, 1.0, seed=1, offset=1.0)
    yhat, S = output_sensitivities(d.theta, u)
    assert_allclose(yhat, d.simulate(u), rtol=0, atol=1e-12 * np.abs(yhat).max())
    assert S.shape == (2, 6, u.size)
    for m in range(6):
        h = 1e-6 * abs(d.theta[m])
        tp, tm = d.theta.copy(), d.theta.copy()
        tp[m] += h
        tm[m] -= h
        y_plus = DiscreteTF.from_theta(tp, d.dt).simulate(u)
        y_minus = DiscreteTF.from_theta(tm, d.dt).simulate(u)
        fd = (y_plus - y_minus) / (2 * h)
        for j in range(2):
            # Central differences: truncation O(h^2), rounding ~1e-16/h relative; a zero
            # sensitivity (the other output's numerator) must be exactly zero.
            scale = np.abs(fd[j]).max()
            if scale == 0.0:
                assert np.all(S[j, m] == 0.0)
            else:
                assert_allclose(S[j, m], fd[j], rtol=0, atol=1e-5 * scale, err_msg=f"output {j}, theta {m}")


def test_output_sensitivities_of_a_numerator_are_zero_for_the_other_output() -> None:
    A, B = electromechanical_ss(REFERENCE)
    u = band_limited_noise(200, 1000.0, 100.0, 1.0, seed=1)
    _, S = output_sensitivities(discrete_tf(A, B, 1e-3).theta, u)
    assert np.all(S[0, 4:] == 0.0)
    assert np.all(S[1, 2:4] == 0.0)
    assert np.any(S[0, 2:4] != 0.0) and np.any(S[1, 4:] != 0.0)


def _data(seed: int) -> tuple[np.ndarray, np.ndarray]:
    traj = run_test(REFERENCE, seed=seed)
    return traj.u, np.vstack([traj.i, traj.w])


def test_refine_from_a_perturbed_start_reaches_the_optimum_from_the_truth() -> None:
    u, y = _data(3)
    from_truth = refine(u, y, Q_TRUE, 1e-3)
    start = Q_TRUE * np.array([1.05, 0.95, 1.05, 0.95, 1.05])
    from_off = refine(u, y, start, 1e-3)
    std = np.sqrt(np.diag(from_truth.covariance))
    # Both stop when the predicted chi^2 decrease is below 1e-4, i.e. within ~0.01 std of the
    # optimum; 0.05 std is a safe bound for the distance between the two.
    assert np.all(np.abs(from_off.q - from_truth.q) < 0.05 * std), (from_off.q - from_truth.q) / std
    # The optimum itself lies within 4 std of the truth.
    assert np.all(np.abs(from_truth.q - Q_TRUE) < 4 * std)
    assert 1 <= from_off.iterations <= 10
    assert_allclose(from_off.noise_var, [0.05**2, 1.0**2], rtol=0.1)


def test_refine_with_a_fixed_coordinate_keeps_it_and_gives_it_no_variance() -> None:
    u, y = _data(4)
    q0 = Q_TRUE * np.array([1.03, 0.97, 1.0, 1.04, 0.96])
    fixed = np.array([False, False, True, False, False])
    r = refine(u, y, q0, 1e-3, fixed=fixed)
    assert r.q[2] == q0[2]
    assert np.all(r.covariance[2] == 0.0) and np.all(r.covariance[:, 2] == 0.0)
    std = np.sqrt(np.diag(r.covariance))
    free = ~fixed
    assert np.all(np.abs(r.q[free] - Q_TRUE[free]) < 4 * std[free])


def test_refine_model_output_is_the_simulation_at_the_optimum() -> None:
    u, y = _data(5)
    r = refine(u, y, Q_TRUE, 1e-3)
    R, L, Ke, beta, gamma = r.q
    p = PhysicalParams(R=R, L=L, D=beta * Ke / gamma, J=Ke / gamma, Kt=Ke, Ke=Ke)
    A, B = electromechanical_ss(p)
    expected = discrete_tf(A, B, 1e-3).simulate(u)
    assert_allclose(r.yhat, expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_refine_covariance_matches_the_monte_carlo_spread() -> None:
    # 30 seeded tests: the sample std has a relative standard error 1/sqrt(58) = 13 %, so the
    # ratio of the Monte-Carlo std to the mean reported std lies in 0.7..1.4 (-2.3..+3 SE).
    # The mean is unbiased within 3.5 standard errors of the mean.
    qs, stds = [], []
    for seed in range(100, 130):
        u, y = _data(seed)
        r = refine(u, y, Q_TRUE, 1e-3)
        qs.append(r.q)
        stds.append(np.sqrt(np.diag(r.covariance)))
    q, s = np.array(qs), np.array(stds)
    spread = q.std(axis=0, ddof=1)
    ratio = spread / s.mean(axis=0)
    assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio
    assert np.all(np.abs(q.mean(axis=0) - Q_TRUE) < 3.5 * spread / np.sqrt(len(q)))


def _lose(y: np.ndarray, fraction: float, seed: int) -> np.ndarray:
    """``y`` with a random ``fraction`` of the samples of each output set to NaN (lost frames)."""
    y = y.copy()
    rng = np.random.default_rng(seed)
    for j in range(y.shape[0]):
        y[j, rng.random(y.shape[1]) < fraction] = np.nan
    return y


def test_refine_with_missing_samples_is_the_least_squares_fit_of_the_observed_ones() -> None:
    # Oracle: scipy's least_squares on the observed residuals only (weighted by the noise
    # variances refine reports), with the outputs from DiscreteTF.simulate (the ZOH of
    # actuator.model.statespace, not refine's closed form); its Jacobian gives the covariance.
    from scipy.optimize import least_squares

    u, y = _data(6)
    y = _lose(y, 0.01, seed=6)
    seen = np.isfinite(y)
    r = refine(u, y, Q_TRUE * np.array([1.03, 0.97, 1.02, 1.04, 0.96]), 1e-3)
    assert r.observed is not None and np.array_equal(r.observed, seen)
    assert_allclose(r.n_observed, seen.sum(axis=1))
    sd_noise = np.sqrt(r.noise_var)

    def resid(z: np.ndarray) -> np.ndarray:
        R, L, Ke, beta, gamma = np.exp(z)
        p = PhysicalParams(R=R, L=L, D=beta * Ke / gamma, J=Ke / gamma, Kt=Ke, Ke=Ke)
        yhat = discrete_tf(*electromechanical_ss(p), 1e-3).simulate(u)
        return np.concatenate([(y[j] - yhat[j])[seen[j]] / sd_noise[j] for j in range(2)])

    sol = least_squares(resid, np.log(Q_TRUE), x_scale="jac", xtol=1e-12, ftol=1e-12)
    cov_log = np.linalg.inv(sol.jac.T @ sol.jac)
    assert r.covariance_white is not None
    std = np.sqrt(np.diag(r.covariance_white))
    assert np.all(np.abs(np.log(r.q) - sol.x) * r.q < 0.05 * std)
    assert_allclose(std, r.q * np.sqrt(np.diag(cov_log)), rtol=0.02)
    # The sandwich agrees with it for these white residuals, to its own estimation noise (~5 %).
    assert_allclose(np.sqrt(np.diag(r.covariance)), std, rtol=0.2)
    # The noise variances are those of the observed residuals.
    res = y - r.yhat
    assert_allclose(r.noise_var, [np.var(res[j][seen[j]]) for j in range(2)], rtol=1e-9)


def test_refine_std_grows_as_the_square_root_of_the_lost_fraction() -> None:
    u, y = _data(7)
    full = refine(u, y, Q_TRUE, 1e-3)
    lossy = refine(u, _lose(y, 0.05, seed=7), Q_TRUE, 1e-3)
    # Random losses remove information in proportion: std x sqrt(n / n_observed), within 3 % for
    # the information matrix. The sandwich estimates the score's covariance from the residuals,
    # which adds ~5 % (up to ~3 x that) of noise per record to each std.
    assert full.covariance_white is not None and lossy.covariance_white is not None
    n_obs = float(lossy.n_observed.mean())
    expected = np.sqrt(np.diag(full.covariance_white) * u.size / n_obs)
    assert_allclose(np.sqrt(np.diag(lossy.covariance_white)), expected, rtol=0.03)
    assert_allclose(np.sqrt(np.diag(lossy.covariance)), expected, rtol=0.2)


def test_score_covariance_is_the_bartlett_weighted_sum_of_lagged_score_products() -> None:
    # Oracle: the Newey-West formula written out, M = sum_|l|<=L (1 - |l|/(L+1)) sum_k g(k) g(k-l)'
    # with g(k) = sum_j T' S_j(k) r_j(k) / s_j^2, on random inputs with a correlated score.
    from actuator.identification.refine import _score_covariance, score_lags

    rng = np.random.default_rng(3)
    n, m, p = 900, 6, 4
    S = np.cumsum(rng.standard_normal((2, m, n)), axis=2) * 0.1
    resid = rng.standard_normal((2, n))
    var = np.array([0.3, 2.0])
    T = rng.standard_normal((m, p))
    g = sum(T.T @ (S[j] * resid[j] / var[j]) for j in range(2))
    lags = score_lags(n)
    expected = g @ g.T
    for lag in range(1, lags + 1):
        c = g[:, lag:] @ g[:, :-lag].T
        expected += (1 - lag / (lags + 1)) * (c + c.T)
    assert lags == 10
    assert_allclose(
        _score_covariance(np.einsum("mp,jmk->jpk", T, S), resid, var),
        expected,
        rtol=1e-10,
        atol=1e-10 * np.abs(expected).max(),
    )

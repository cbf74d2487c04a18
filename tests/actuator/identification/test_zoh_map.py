"""The ZOH map's closed form and its complex-step Jacobian against scipy's matrix exponential.

Oracle: `actuator.model.statespace.discrete_tf` (``scipy.linalg.expm`` of the augmented matrix, a
Pade approximant: no eigenvalues, exactly real at a real matrix), differentiated by a complex step
in log q (central differences agree with it to their own error, ~1e-7 here). Tolerance 1e-9 of a
column's largest entry: far above the oracle's rounding, far below the errors a wrong derivative
makes (the complex form of complex poles left rounding of 1e-17 in the imaginary parts, which the
complex step of 1e-20 turned into errors of order one).
"""

from __future__ import annotations

import numpy as np
import pytest

from actuator.identification.zoh_map import theta, theta_jacobian
from actuator.model.statespace import discrete_tf, identifiable_ss

DT = 1e-3
GAIN = 2.0


def _oracle_theta(q: np.ndarray) -> np.ndarray:
    A, B = identifiable_ss(q, GAIN)
    return discrete_tf(A, B, DT).theta


def _oracle_jacobian(q: np.ndarray, h: float = 1e-20) -> np.ndarray:
    cols = []
    for k in range(q.size):
        qc = q.astype(complex)
        qc[k] *= np.exp(1j * h)
        cols.append(_oracle_theta(qc).imag / h)
    return np.array(cols).T


def _draws(underdamped: bool, n: int, seed: int) -> list[np.ndarray]:
    """Identifiable sets ``[R, L, Ke, D/J, Kt/J]`` of lab-to-fleet scale with the poles asked for."""
    rng = np.random.default_rng(seed)
    out: list[np.ndarray] = []
    while len(out) < n:
        R, L, Ke = 10 ** rng.uniform(-1, 1), 10 ** rng.uniform(-4, -2), 10 ** rng.uniform(-2, 0)
        beta, gamma = 10 ** rng.uniform(-1, 3), 10 ** rng.uniform(1, 5)
        disc = (R / L - beta) ** 2 - 4.0 * Ke / L * gamma  # (l1 - l2)^2 of the continuous poles
        if (disc < 0.0) == underdamped and abs(disc) > 1e-4 * (R / L + beta) ** 2:
            out.append(np.array([R, L, Ke, beta, gamma]))
    return out


@pytest.mark.parametrize("underdamped", [False, True])
def test_theta_matches_the_matrix_exponential(underdamped: bool) -> None:
    for q in _draws(underdamped, 40, seed=11):
        expected = _oracle_theta(q)
        np.testing.assert_allclose(theta(q, DT, GAIN), expected, rtol=0, atol=1e-10 * np.abs(expected).max())


@pytest.mark.parametrize("underdamped", [False, True])
def test_jacobian_matches_the_derivative_of_the_matrix_exponential(underdamped: bool) -> None:
    free = np.ones(5, dtype=bool)
    for q in _draws(underdamped, 40, seed=12):
        expected = _oracle_jacobian(q)
        got = theta_jacobian(q, DT, GAIN, free)
        scale = np.abs(expected).max(axis=0, keepdims=True)
        err = np.abs(got - expected) / scale
        assert err.max() < 1e-9, (q.tolist(), float(err.max()))


def test_jacobian_of_the_friction_gain_is_its_column() -> None:
    """theta is linear in tau = Tc / J; its derivative is the friction input's columns at tau = 1."""
    for q in _draws(True, 5, seed=13) + _draws(False, 5, seed=14):
        full = theta(q, DT, GAIN, tau=1.0)
        J = theta_jacobian(q, DT, GAIN, np.zeros(5, dtype=bool), tau=0.7)
        expected = np.concatenate([np.zeros(6), full[6:]])
        np.testing.assert_allclose(J[:, 0], expected, rtol=0, atol=1e-12 * np.abs(full).max())


@pytest.mark.parametrize("nudge", [0.0, 1e-9, -1e-9, 1e-7, -1e-7, 1e-5, -1e-5, 1e-3, -1e-3])
def test_jacobian_is_right_near_repeated_poles(nudge: float) -> None:
    """At and near a double pole, values and complex-step Jacobian alike. The closed form's
    complex-step derivatives lost about eps (scale / gap)^3 there (1.6 % of the Jacobian with
    the poles 1.5e-5 apart, relative to their size); near repeated poles the general exponential
    is taken. Here (R/L - D/J)^2 = 4 (Ke/L)(Kt/J) at nudge 0."""
    free = np.array([True, True, False, True, True])
    q = np.array([2.0, 1e-3, 0.05, 1000.0 * (1.0 + nudge), 5000.0])
    expected = _oracle_theta(q)
    np.testing.assert_allclose(theta(q, DT, GAIN), expected, rtol=0, atol=1e-10 * np.abs(expected).max())
    jac = theta_jacobian(q, DT, GAIN, free)
    want = _oracle_jacobian(q)[:, free]
    err = np.abs(jac - want) / np.abs(want).max(axis=0, keepdims=True)
    assert err.max() < 1e-8, float(err.max())
    with_tau = theta_jacobian(q, DT, GAIN, free, tau=0.5)
    np.testing.assert_allclose(with_tau[:6, :4], jac, rtol=0, atol=1e-9 * np.abs(jac).max())

"""Maximum-likelihood refinement on the identifiable physical set, from the SRIV solution.

The discrete model of SRIV has six free coefficients, the physics five (the speed numerator of the
ZOH model is tied to the rest). Gauss-Newton on ``log q``, ``q = [R, L, Ke, D/J, Kt/J]``, with the
output-error criterion ``sum_j |y_j - yhat_j(q)|^2 / s_j^2`` is the maximum-likelihood estimate for
white Gaussian sensor noise; started from the (consistent) SRIV solution it converges in a few
steps, and its inverse information matrix is the Cramer-Rao bound evaluated at the estimate.

Sensitivities come from the discrete transfer functions (``d yhat / d a_k = -q^-k yhat / A``,
``d yhat / d b_k = q^-k u / A``), chained with the Jacobian of the ZOH map from ``log q`` to the
discrete coefficients, so one step costs five IIR filter passes over the record.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import linalg, signal

from actuator.model import discrete_tf, identifiable_ss

__all__ = ["Refinement", "output_sensitivities", "refine"]

Array = NDArray[np.float64]


def _theta(q: Array, dt: float, amplifier_gain: float) -> Array:
    A, B = identifiable_ss(q, amplifier_gain)
    return discrete_tf(A, B, dt).theta


def _theta_jacobian(q: Array, dt: float, amplifier_gain: float, free: Array) -> Array:
    """``d theta / d log q`` for the free coordinates, shape (6, n_free).

    Complex-step differentiation: the ZOH map is analytic, so ``Im theta(q e^{ih}) / h`` is the
    derivative to machine precision with one evaluation per coordinate and no cancellation.
    """
    h = 1e-20
    cols = []
    for k in np.flatnonzero(free):
        qc = q.astype(complex)
        qc[k] *= np.exp(1j * h)
        A, B = identifiable_ss(qc, amplifier_gain)
        cols.append(discrete_tf(A, B, dt).theta.imag / h)
    return np.column_stack(cols)


def _filtered_input(theta: Array, u: Array) -> tuple[Array, Array]:
    """``v = u / A`` and ``v2 = v / A`` for the model's denominator."""
    den = np.array([1.0, theta[0], theta[1]])
    v = signal.lfilter([1.0], den, u)
    return v, signal.lfilter([1.0], den, v)


def _outputs(theta: Array, v: Array) -> Array:
    """``yhat_j = B_j v`` with ``B_j = b_j1 q^-1 + b_j2 q^-2``, shape (2, n)."""
    # np.empty, not np.zeros: a large calloc maps fresh zero pages, which costs more than the filter.
    out = np.empty((2, v.size))
    for j in range(2):
        out[j, 0] = 0.0
        out[j, 1:] = theta[2 + 2 * j] * v[:-1]
        out[j, 2:] += theta[3 + 2 * j] * v[:-2]
    return out


def output_sensitivities(theta: Array, u: Array) -> tuple[Array, Array]:
    """Noise-free outputs and their derivatives with respect to the discrete coefficients.

    Parameters
    ----------
    theta : ndarray, shape (6,)
        ``[a1, a2, b_i1, b_i2, b_w1, b_w2]`` (see `DiscreteTF`).
    u : ndarray, shape (n,)
        Input [V].

    Returns
    -------
    yhat : ndarray, shape (2, n)
        Current [A] and speed [rad/s] from rest.
    S : ndarray, shape (2, 6, n)
        ``S[j, m, k] = d yhat_j(k) / d theta_m`` (one contiguous row per coefficient).
    """
    v, v2 = _filtered_input(theta, u)
    yhat = _outputs(theta, v)
    z = _outputs(theta, v2)  # yhat_j / A
    n = u.size
    S = np.empty((2, 6, n))
    S[:, :, :2] = 0.0
    S[0, 4:] = 0.0  # the current does not depend on the speed numerator, nor the speed on the current's
    S[1, 2:4] = 0.0
    for j in range(2):
        S[j, 0, 1:] = -z[j, :-1]
        S[j, 1, 2:] = -z[j, :-2]
        S[j, 2 + 2 * j, 1:] = v[:-1]
        S[j, 3 + 2 * j, 2:] = v[:-2]
    return yhat, S


@dataclass(frozen=True)
class Refinement:
    """Result of `refine`.

    Attributes
    ----------
    q : ndarray, shape (5,)
        ``[R, L, Ke, D/J, Kt/J]`` at the optimum.
    covariance : ndarray, shape (5, 5)
        Covariance of q (zero rows and columns for fixed coordinates).
    noise_var : ndarray, shape (2,)
        Residual variance of current [A^2] and speed [(rad/s)^2].
    yhat : ndarray, shape (2, n)
        Model outputs at the optimum.
    iterations : int
        Gauss-Newton steps taken.
    """

    q: Array
    covariance: Array
    noise_var: Array
    yhat: Array
    iterations: int


def refine(
    u: Array,
    y: Array,
    q0: Array,
    dt: float,
    amplifier_gain: float = 1.0,
    *,
    fixed: Array | None = None,
    max_iter: int = 10,
    tol: float = 1e-4,
) -> Refinement:
    """Gauss-Newton output-error fit of ``q = [R, L, Ke, D/J, Kt/J]`` from a starting point.

    Parameters
    ----------
    u : ndarray, shape (n,)
        Amplifier input [V].
    y : ndarray, shape (2, n)
        Measured current [A] and speed [rad/s].
    q0 : ndarray, shape (5,)
        Starting point, all positive (the SRIV solution through the physical transform).
    dt : float
        Sample period [s].
    amplifier_gain : float
        Ag [V/V].
    fixed : ndarray of bool, shape (5,), optional
        Coordinates held at their starting value (Ke when it is known).
    max_iter : int
        Upper bound on the Gauss-Newton steps.
    tol : float
        Stop when the predicted decrease of the weighted criterion (a chi-square: 1 is a step of
        one standard deviation) falls below this.
    """
    free = np.ones(5, dtype=bool) if fixed is None else ~np.asarray(fixed, dtype=bool)
    q = np.asarray(q0, dtype=float).copy()
    yhat, S = output_sensitivities(_theta(q, dt, amplifier_gain), u)
    resid = y - yhat
    var = np.maximum(resid.var(axis=1), 1e-300)
    iterations = 0
    for iterations in range(1, max_iter + 1):  # noqa: B007 - the count is returned
        normal, grad = _normal_equations(S, resid, var, _theta_jacobian(q, dt, amplifier_gain, free))
        step = linalg.solve(normal, grad, assume_a="pos")
        # Predicted decrease of the criterion, in units of chi^2: below tol the step is a tiny
        # fraction of a standard deviation, so take it and stop.
        if float(step @ grad) < tol:
            q[free] *= np.exp(step)
            theta = _theta(q, dt, amplifier_gain)
            yhat = _outputs(theta, _filtered_input(theta, u)[0])
            resid = y - yhat
            break
        cost = float(np.sum(np.sum(resid**2, axis=1) / var))
        for _ in range(20):  # halve the step until the criterion decreases
            q_new = q.copy()
            q_new[free] *= np.exp(step)
            theta_new = _theta(q_new, dt, amplifier_gain)
            resid_new = y - _outputs(theta_new, _filtered_input(theta_new, u)[0])
            if float(np.sum(np.sum(resid_new**2, axis=1) / var)) <= cost:
                break
            step *= 0.5
        else:
            break  # no decrease along the Gauss-Newton direction: at the optimum to precision
        q = q_new
        yhat, S = output_sensitivities(theta_new, u)
        resid = y - yhat
        var = np.maximum(resid.var(axis=1), 1e-300)
    # The information matrix of the last step; the final step moved q by far less than its std.
    cov_log = linalg.inv(normal)
    cov = np.zeros((5, 5))
    idx = np.flatnonzero(free)
    cov[np.ix_(idx, idx)] = cov_log * np.outer(q[idx], q[idx])
    return Refinement(q, cov, resid.var(axis=1), yhat, iterations)


def _normal_equations(S: Array, resid: Array, var: Array, T: Array) -> tuple[Array, Array]:
    """Gauss-Newton normal equations in ``log q``: ``sum_j T' S_j' S_j T / s_j^2`` and the gradient."""
    normal = np.zeros((T.shape[1], T.shape[1]))
    grad = np.zeros(T.shape[1])
    for j in range(S.shape[0]):
        normal += T.T @ (S[j] @ S[j].T) @ T / var[j]
        grad += T.T @ (S[j] @ resid[j]) / var[j]
    return normal, grad

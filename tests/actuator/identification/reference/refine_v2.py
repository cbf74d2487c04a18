"""Frozen refinement of analysis version 2 before the speed work (the oracle of test_reference.py).

Maximum-likelihood refinement on the identifiable physical set, from the SRIV solution.

The discrete model of SRIV has six free coefficients, the physics five (the speed numerator of the
ZOH model is tied to the rest). Gauss-Newton on ``log q``, ``q = [R, L, Ke, D/J, Kt/J]``, with the
output-error criterion ``sum_j |y_j - yhat_j(q)|^2 / s_j^2`` is the maximum-likelihood estimate for
white Gaussian sensor noise; started from the (consistent) SRIV solution it converges in a few
steps, and its inverse information matrix is the Cramer-Rao bound evaluated at the estimate.

Sensitivities come from the discrete transfer functions (``d yhat / d a_k = -q^-k yhat / A``,
``d yhat / d b_k = q^-k u / A``), chained with the Jacobian of the ZOH map from ``log q`` to the
discrete coefficients, so one step costs five IIR filter passes over the record.

The covariance is the sandwich ``H^-1 M H^-1`` of the Gauss-Newton information ``H`` and the
Newey-West estimate ``M`` of the score's covariance from its per-sample contributions
(`_score_covariance`). For white residuals ``E M = H`` and this is the Cramer-Rao bound at the
estimate. When effects outside the model leave the residuals correlated in time or with the
signal, ``H^-1`` alone understates the variance: sampling jitter of a few tens of microseconds,
for instance, adds a current error proportional to dI/dt, which is what L is fitted on, and made
the std of L about 15-30 % too small with the default 100 Hz noise test.

Missing output samples (NaN: lost frames) are left out of the criterion: the model output is
driven by u alone, so a missing measurement only drops its residual (and its row of the
sensitivities). The information matrix then sums over the observed samples, so the reported
covariance accounts for what was lost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from actuator.model.statespace import identifiable_ss, zoh

__all__ = ["Refinement", "friction_score", "output_sensitivities", "refine"]

Array = NDArray[np.float64]


def _zoh2(A: Array, B: Array, dt: float) -> tuple[Array, Array] | None:
    """Closed-form ZOH of a 2-state system (Putzer's formula), or None near repeated poles.

    ``exp(A t) = c0 I + c1 A`` with scalar functions of the two eigenvalues; the same for the
    integral that gives ``Bd``. Ten times faster than a general `expm` for these tiny matrices,
    and analytic, so complex-step derivatives pass through it.
    """
    tr = A[0, 0] + A[1, 1]
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    root = np.sqrt(complex(tr * tr - 4.0 * det)) if not np.iscomplexobj(A) else np.sqrt(tr * tr - 4.0 * det)
    l1, l2 = (tr + root) / 2.0, (tr - root) / 2.0
    gap = l1 - l2
    if abs(gap) < 1e-6 * max(abs(l1), abs(l2), 1.0 / dt) or abs(l1) * dt < 1e-9 or abs(l2) * dt < 1e-9:
        return None
    e1, e2 = np.exp(l1 * dt), np.exp(l2 * dt)
    c0 = (l1 * e2 - l2 * e1) / gap
    c1 = (e1 - e2) / gap
    f1, f2 = (e1 - 1.0) / l1, (e2 - 1.0) / l2  # integrals of exp(l s) over one period
    d0 = (l1 * f2 - l2 * f1) / gap
    d1 = (f1 - f2) / gap
    eye = np.eye(2)
    Ad = c0 * eye + c1 * A
    Bd = (d0 * eye + d1 * A) @ B
    if not np.iscomplexobj(A):
        Ad, Bd = Ad.real, Bd.real
    return Ad, Bd


def _theta(q: Array, dt: float, amplifier_gain: float, tau: complex | float | None = None) -> Array:
    """Discrete coefficients ``[a1, a2, (b_i1, b_i2, b_w1, b_w2) per input]``.

    The inputs are the voltage and, when ``tau`` is given, a friction-torque input of unit shape
    (the sign of the speed) scaled by ``tau = Tc / J`` [rad/s^2].
    """
    A, B = identifiable_ss(q, amplifier_gain)
    if tau is not None:
        B = np.hstack([B, np.array([[0.0 * tau], [-tau]])])
    fast = _zoh2(A, B, dt)
    Ad, Bd = fast if fast is not None else zoh(A, B, dt)
    a = np.array([-np.trace(Ad), np.linalg.det(Ad)])
    # Numerators C_j adj(zI - Ad) b for each input column b, outputs I = x1 and w = x2.
    parts = [a]
    for m in range(Bd.shape[1]):
        b = Bd[:, m]
        parts.append(
            np.array([b[0], -Ad[1, 1] * b[0] + Ad[0, 1] * b[1], b[1], Ad[1, 0] * b[0] - Ad[0, 0] * b[1]])
        )
    return np.concatenate(parts)


def _theta_jacobian(
    q: Array, dt: float, amplifier_gain: float, free: Array, tau: float | None = None
) -> Array:
    """``d theta / d (log q_free, tau)``, shape (len(theta), n_free [+ 1]).

    Complex-step differentiation: the ZOH map is analytic, so ``Im theta(q e^{ih}) / h`` is the
    derivative to machine precision with one evaluation per coordinate and no cancellation.
    """
    h = 1e-20
    cols = []
    for k in np.flatnonzero(free):
        qc = q.astype(complex)
        qc[k] *= np.exp(1j * h)
        cols.append(_theta(qc, dt, amplifier_gain, tau).imag / h)
    if tau is not None:
        cols.append(_theta(q.astype(complex), dt, amplifier_gain, tau + 1j * h).imag / h)
    return np.column_stack(cols)


def _filtered(theta: Array, x: Array) -> tuple[Array, Array]:
    """``x / A`` and ``x / A^2`` for the model's denominator (x may hold several rows)."""
    den = np.array([1.0, theta[0], theta[1]])
    v = signal.lfilter([1.0], den, x, axis=-1)
    return v, signal.lfilter([1.0], den, v, axis=-1)


def _outputs(theta: Array, v: Array) -> Array:
    """``yhat_j = sum_m B_mj v_m`` with ``B_mj = b_mj1 q^-1 + b_mj2 q^-2``, shape (2, n).

    ``v`` holds the inputs filtered by 1/A, shape (n_inputs, n) or (n,).
    """
    v = np.atleast_2d(v)
    # np.empty, not np.zeros: a large calloc maps fresh zero pages, which costs more than the filter.
    out = np.empty((2, v.shape[1]))
    out[:, :2] = 0.0
    for j in range(2):
        out[j, 1:] = 0.0
        for m in range(v.shape[0]):
            c = 2 + 4 * m + 2 * j
            out[j, 1:] += theta[c] * v[m, :-1]
            out[j, 2:] += theta[c + 1] * v[m, :-2]
    return out


def _sensitivities(theta: Array, inputs: Array) -> tuple[Array, Array, Array]:
    """Model outputs, their derivatives ``S[j, m, k] = d yhat_j(k) / d theta_m`` and ``inputs / A``."""
    v, v2 = _filtered(theta, inputs)
    yhat = _outputs(theta, v)
    z = _outputs(theta, v2)  # yhat_j / A
    n = inputs.shape[1]
    S = np.empty((2, theta.size, n))
    S[:, :, :2] = 0.0
    for j in range(2):
        S[j, 0, 1:] = -z[j, :-1]
        S[j, 1, 2:] = -z[j, :-2]
        for m in range(inputs.shape[0]):
            own, other = 2 + 4 * m + 2 * j, 2 + 4 * m + 2 * (1 - j)
            S[j, own, 1:] = v[m, :-1]
            S[j, own + 1, 2:] = v[m, :-2]
            S[j, other : other + 2] = 0.0  # one output does not depend on the other's numerator
    return yhat, S, v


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
    yhat, S, _ = _sensitivities(theta, np.atleast_2d(u))
    return yhat, S


@dataclass(frozen=True)
class Refinement:
    """Result of `refine`.

    Attributes
    ----------
    q : ndarray, shape (5,)
        ``[R, L, Ke, D/J, Kt/J]`` at the optimum.
    covariance : ndarray, shape (5, 5) or (6, 6)
        Covariance of ``q`` (and of ``tau`` last, with a friction-torque input), the sandwich of
        `_score_covariance`; zero rows and columns for fixed coordinates.
    noise_var : ndarray, shape (2,)
        Residual variance of current [A^2] and speed [(rad/s)^2].
    yhat : ndarray, shape (2, n)
        Model outputs at the optimum.
    iterations : int
        Gauss-Newton steps taken.
    tau : float or None
        Coulomb friction torque over inertia, ``Tc / J`` [rad/s^2], when it was estimated.
    cost : float
        The weighted criterion at the optimum, ``sum_j |y_j - yhat_j|^2 / s_j^2``.
    sensitivity : ndarray, shape (2, n, n_free), optional
        ``d yhat_j / d log q_free`` at (very nearly) the optimum, for score tests.
    converged : bool
        False when the iteration limit was reached before the step became negligible.
    """

    q: Array
    covariance: Array
    noise_var: Array
    yhat: Array
    iterations: int
    tau: float | None = None
    cost: float = 0.0
    sensitivity: Array | None = None
    converged: bool = True
    observed: Array | None = None
    covariance_white: Array | None = None

    @property
    def n_observed(self) -> Array:
        """Measured samples per output, shape (2,)."""
        if self.observed is None:
            return np.full(2, float(self.yhat.shape[1]))
        return np.asarray(self.observed.sum(axis=1), dtype=float)


def refine(
    u: Array,
    y: Array,
    q0: Array,
    dt: float,
    amplifier_gain: float = 1.0,
    *,
    fixed: Array | None = None,
    torque_shape: Array | None = None,
    max_iter: int = 10,
    tol: float = 1e-4,
) -> Refinement:
    """Gauss-Newton output-error fit of ``q = [R, L, Ke, D/J, Kt/J]`` from a starting point.

    Parameters
    ----------
    u : ndarray, shape (n,)
        Amplifier input [V].
    y : ndarray, shape (2, n)
        Measured current [A] and speed [rad/s]; NaN marks a missing sample, left out of the fit.
    q0 : ndarray, shape (5,)
        Starting point, all positive (the SRIV solution through the physical transform).
    dt : float
        Sample period [s].
    amplifier_gain : float
        Ag [V/V].
    fixed : ndarray of bool, shape (5,), optional
        Coordinates held at their starting value (Ke when it is known).
    torque_shape : ndarray, shape (n,), optional
        Shape of a friction torque opposing the motion (the sign of the speed, in -1..1): adds
        ``tau = Tc / J`` to the estimate, started from 0, so that Coulomb friction is modelled.
    max_iter : int
        Upper bound on the Gauss-Newton steps.
    tol : float
        Stop when the predicted decrease of the weighted criterion (a chi-square: 1 is a step of
        one standard deviation) falls below this.
    """
    free = np.ones(5, dtype=bool) if fixed is None else ~np.asarray(fixed, dtype=bool)
    inputs = np.atleast_2d(u) if torque_shape is None else np.vstack([u, torque_shape])
    y = np.asarray(y, dtype=float)
    observed: Array | None = np.isfinite(y)
    assert observed is not None
    if observed.all():
        observed = None
    else:
        y = np.where(observed, y, 0.0)
    mask = _Mask(observed)
    tau = None if torque_shape is None else 0.0
    q = np.asarray(q0, dtype=float).copy()
    n_free = int(np.count_nonzero(free))
    converged = False
    theta = _theta(q, dt, amplifier_gain, tau)
    yhat, S, _ = _sensitivities(theta, inputs)
    S = mask.rows(S)
    resid = mask.resid(y - yhat)
    var = np.maximum(mask.var(resid), 1e-300)
    iterations = 0
    for iterations in range(1, max_iter + 1):  # noqa: B007 - the count is returned
        T = _theta_jacobian(q, dt, amplifier_gain, free, tau)
        normal, grad = _normal_equations(S, resid, var, T)
        step = np.linalg.solve(normal, grad).astype(float, copy=False)
        # Trust region: no coordinate moves by more than a factor e^0.5 in one step, so that a
        # start far from the optimum (or data the model cannot explain) cannot overflow.
        step *= min(1.0, 0.5 / max(float(np.max(np.abs(step[:n_free]), initial=0.0)), 1e-300))
        # Predicted decrease of the criterion, in units of chi^2: below tol the step is a tiny
        # fraction of a standard deviation, so take it and stop.
        if float(step @ grad) < tol:
            q, tau = _apply(q, tau, free, step)
            theta = _theta(q, dt, amplifier_gain, tau)
            yhat = _outputs(theta, _filtered(theta, inputs)[0])
            resid = mask.resid(y - yhat)
            converged = True
            break
        cost = _cost(resid, var)
        for _ in range(20):  # halve the step until the criterion decreases
            q_new, tau_new = _apply(q, tau, free, step)
            theta_new = _theta(q_new, dt, amplifier_gain, tau_new)
            resid_new = mask.resid(y - _outputs(theta_new, _filtered(theta_new, inputs)[0]))
            if _cost(resid_new, var) <= cost:
                break
            step *= 0.5
        else:
            converged = True  # no decrease along the Gauss-Newton direction: at the optimum to precision
            break
        q, tau = q_new, tau_new
        yhat, S, _ = _sensitivities(theta_new, inputs)
        S = mask.rows(S)
        resid = mask.resid(y - yhat)
        var = np.maximum(mask.var(resid), 1e-300)
    # The information matrix of the last step; the final step moved q by far less than its std.
    bread = np.linalg.inv(normal)
    cov_z = bread @ _score_covariance(S, resid, var, T) @ bread
    n_p = 5 if tau is None else 6
    idx = np.flatnonzero(np.append(free, [True] * (n_p - 5)))
    scale = np.append(q, [1.0] * (n_p - 5))[idx]  # log coordinates for q, linear for tau
    cov = np.zeros((n_p, n_p))
    cov[np.ix_(idx, idx)] = cov_z * np.outer(scale, scale)
    cov_white = np.zeros((n_p, n_p))
    cov_white[np.ix_(idx, idx)] = bread * np.outer(scale, scale)
    sens = np.stack([S[j].T @ T for j in range(2)])
    return Refinement(
        q,
        cov,
        mask.var(resid),
        yhat,
        iterations,
        tau,
        _cost(resid, var),
        sens,
        converged,
        observed,
        cov_white,
    )


def score_lags(n: int) -> int:
    """Lag window of `_score_covariance` for ``n`` samples: ``round(n^(1/3))``, 16 for 4000."""
    root: float = float(n) ** (1.0 / 3.0)
    return max(1, round(root))


def _score_covariance(S: Array, resid: Array, var: Array, T: Array) -> Array:
    """Newey-West covariance of the score ``g = sum_k g(k)``, ``g(k) = sum_j T' S_j(k) r_j(k) / s_j^2``.

    ``M = sum_|l|<=L w_l sum_k g(k) g(k - l)'`` with the Bartlett taper ``w_l = 1 - |l| / (L + 1)``
    (positive semi-definite) over ``L = score_lags(n)`` lags. Built from the per-sample score
    contributions, it holds for residuals that are correlated in time, between the outputs, or
    whose variance follows the signal (sampling jitter, quantisation); for white residuals its
    expectation is the information matrix. Missing samples contribute zeros.
    """
    n = S.shape[2]
    g = T.T @ (S[0] * (resid[0] / var[0]))
    for j in range(1, S.shape[0]):
        g += T.T @ (S[j] * (resid[j] / var[j]))
    # The Bartlett-weighted sum of the lag products is (1 / (L + 1)) h h' for the moving sums
    # h(k) = g(k) + .. + g(k - L) over the full overlap: one product instead of L + 1.
    lags = score_lags(n)
    padded = np.zeros((g.shape[0], n + lags))
    padded[:, :n] = g
    cs = np.cumsum(padded, axis=1)
    h = cs.copy()
    h[:, lags + 1 :] -= cs[:, : -(lags + 1)]
    return np.asarray(h @ h.T / (lags + 1.0), dtype=float)


class _Mask:
    """Leaves the missing samples out of residuals, sensitivities and variances."""

    def __init__(self, observed: Array | None) -> None:
        self.observed = observed
        self.count = None if observed is None else np.maximum(observed.sum(axis=1), 1)

    def resid(self, r: Array) -> Array:
        """Residuals with zeros at the missing samples."""
        return r if self.observed is None else np.where(self.observed, r, 0.0)

    def rows(self, S: Array) -> Array:
        """Sensitivities ``S[j, m, k]`` with zeros at the missing samples of output j."""
        if self.observed is not None:
            S *= self.observed[:, None, :]
        return S

    def var(self, r: Array) -> Array:
        """Variance per output over the observed samples (``r`` is zero at the missing ones)."""
        if self.observed is None or self.count is None:
            return np.asarray(r.var(axis=1), dtype=float)
        mean = r.sum(axis=1) / self.count
        dev = np.where(self.observed, r - mean[:, None], 0.0)
        return np.asarray((dev**2).sum(axis=1) / self.count, dtype=float)


def friction_score(
    u: Array,
    y: Array,
    fit: Refinement,
    dt: float,
    amplifier_gain: float = 1.0,
    *,
    torque_shape: Array,
) -> float:
    """Score (Lagrange-multiplier) statistic for adding Coulomb friction to a fitted model.

    ``g^2 / (I_tt - I_tq I_qq^-1 I_qt)`` at ``tau = 0``: the chi-square decrease that one
    Gauss-Newton step would bring. Without Coulomb friction it is chi-square distributed with
    one degree of freedom, so 25 is a five-sigma effect. It reuses the fit's sensitivities and
    costs one filter pass, not a second fit.

    Parameters
    ----------
    u, y : ndarray
        The record, as for `refine`.
    fit : Refinement
        The fit without friction torque (with its ``sensitivity``).
    dt : float
        Sample period [s].
    amplifier_gain : float
        Ag [V/V].
    torque_shape : ndarray, shape (n,)
        Shape of the friction torque (the sign of the speed).
    """
    if fit.sensitivity is None:
        raise ValueError("the fit carries no sensitivities")
    theta = _theta(fit.q, dt, amplifier_gain, 1.0)
    v, _ = _filtered(theta, torque_shape)
    # Response of the outputs to the torque input at tau = 1: d yhat / d tau at tau = 0.
    ys = _outputs(np.concatenate([theta[:2], theta[6:10]]), v)
    resid = y - fit.yhat
    if fit.observed is not None:  # missing samples carry no information
        ys = np.where(fit.observed, ys, 0.0)
        resid = np.where(fit.observed, resid, 0.0)
    info_qq = np.zeros((fit.sensitivity.shape[2],) * 2)
    info_qt = np.zeros(fit.sensitivity.shape[2])
    info_tt = grad = 0.0
    for j in range(2):
        w = 1.0 / max(float(fit.noise_var[j]), 1e-300)
        G = fit.sensitivity[j]
        info_qq += w * G.T @ G
        info_qt += w * G.T @ ys[j]
        info_tt += w * float(ys[j] @ ys[j])
        grad += w * float(ys[j] @ resid[j])
    schur = info_tt - float(info_qt @ np.linalg.solve(info_qq, info_qt))
    return grad**2 / max(schur, 1e-300)


def _apply(q: Array, tau: float | None, free: Array, step: Array) -> tuple[Array, float | None]:
    """A step in ``(log q_free, tau)``."""
    q_new = q.copy()
    n_free = int(np.count_nonzero(free))
    q_new[free] *= np.exp(step[:n_free])
    return q_new, (None if tau is None else tau + float(step[n_free]))


def _cost(resid: Array, var: Array) -> float:
    return float(np.sum(np.sum(resid**2, axis=1) / var))


def _normal_equations(S: Array, resid: Array, var: Array, T: Array) -> tuple[Array, Array]:
    """Gauss-Newton normal equations in ``log q``: ``sum_j T' S_j' S_j T / s_j^2`` and the gradient."""
    normal = np.zeros((T.shape[1], T.shape[1]))
    grad = np.zeros(T.shape[1])
    for j in range(S.shape[0]):
        normal += T.T @ (S[j] @ S[j].T) @ T / var[j]
        grad += T.T @ (S[j] @ resid[j]) / var[j]
    return normal, grad

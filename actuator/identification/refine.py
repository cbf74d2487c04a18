"""Maximum-likelihood refinement on the identifiable physical set, from the SRIV solution.

The discrete model of SRIV has six free coefficients, the physics five (the speed numerator of the
ZOH model is tied to the rest). Gauss-Newton on ``log q``, ``q = [R, L, Ke, D/J, Kt/J]``, with the
output-error criterion ``sum_j |y_j - yhat_j(q)|^2 / s_j^2`` is the maximum-likelihood estimate for
white Gaussian sensor noise; started from the (consistent) SRIV solution it converges in a few
steps, and its inverse information matrix is the Cramer-Rao bound evaluated at the estimate.

Sensitivities come from the discrete transfer functions (``d yhat / d a_k = -q^-k yhat / A``,
``d yhat / d b_k = q^-k u / A``), chained with the Jacobian of the ZOH map from ``log q`` to the
discrete coefficients (`actuator.identification.zoh_map`). Both are linear in a few lags of
``u / A`` and ``u / A^2``, so the sensitivities in ``log q`` of both outputs are one small matrix
product over five lag rows (`_chained`), and a Gauss-Newton step costs two IIR filter passes over
the record (the line search's ``u / A`` is kept for the next step).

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
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from actuator.identification.zoh_map import theta as _theta
from actuator.identification.zoh_map import theta_jacobian as _theta_jacobian

__all__ = ["Refinement", "friction_score", "output_sensitivities", "refine"]

Array = NDArray[np.float64]


def _filtered(theta: Array, x: Array) -> Array:
    """``x / A`` for the model's denominator, row by row (one filter call for every row)."""
    return np.asarray(signal.lfilter([1.0], [1.0, theta[0], theta[1]], x, axis=-1), dtype=float)


def _outputs(theta: Array, v: Array) -> Array:
    """``yhat_j = sum_m B_mj v_m`` with ``B_mj = b_mj1 q^-1 + b_mj2 q^-2``, shape (2, n).

    ``v`` holds the inputs filtered by 1/A, shape (n_inputs, n) or (n,).
    """
    v = np.atleast_2d(v)
    b = theta[2:].reshape(v.shape[0], 2, 2)  # [input m, output j, lag]
    # np.empty, not np.zeros: a large calloc maps fresh zero pages, which costs more than the filter.
    out = np.empty((2, v.shape[1]))
    out[:, :2] = 0.0
    out[:, 1] = b[0, :, 0] * v[0, 0]
    out[:, 2:] = b[0, :, :1] * v[0, 1:-1] + b[0, :, 1:] * v[0, :-2]
    for m in range(1, v.shape[0]):
        out[:, 1] += b[m, :, 0] * v[m, 0]
        out[:, 2:] += b[m, :, :1] * v[m, 1:-1] + b[m, :, 1:] * v[m, :-2]
    return out


# The lags of the filtered inputs that the sensitivities are made of, per input: u/A^2 delayed
# by 2, 3, 4 samples (the a-coefficients' terms, -q^-k yhat/A, through the numerators) and u/A
# delayed by 1 and 2 (the b-coefficients' terms).
_LAGS = ((1, 2), (1, 3), (1, 4), (0, 1), (0, 2))


def _lag_rows(v: Array, v2: Array) -> Array:
    """The rows `_LAGS` of ``v = inputs / A`` and ``v2 = inputs / A^2``, zero before the start.

    Returns shape (5 n_inputs, n).
    """
    n_in, n = v.shape
    L = np.zeros((len(_LAGS) * n_in, n))
    for m in range(n_in):
        for r, (which, lag) in enumerate(_LAGS):
            L[len(_LAGS) * m + r, lag:] = (v2 if which else v)[m, : n - lag]
    return L


def _chained(theta: Array, T: Array, L: Array) -> Array:
    """Sensitivities in the coordinates of ``T``: ``T' S_j`` for each output j, shape (2, p, n).

    ``S[j, m, k] = d yhat_j(k) / d theta_m`` is never formed: ``d yhat / d a_1 = -q^-1 yhat / A``
    is ``-(b_1 q^-2 + b_2 q^-3) u / A^2`` (and likewise for ``a_2``, and for every input), so each
    output's sensitivities are one small coefficient matrix times the lag rows ``L``
    (`_lag_rows`). With ``T = I`` they are ``S`` itself; with the ZOH map's Jacobian, those in
    ``log q``, in one product.
    """
    flat, source = _chain_layout(L.shape[0] // len(_LAGS))
    # M[j] maps the lag rows to S_j: S_j = M[j] L; the coordinates of T then follow as T' M[j].
    M = np.zeros((2, theta.size, L.shape[0]))
    M.ravel()[flat] = np.append(-theta, 1.0)[source]
    C = np.matmul(T.T, M)
    # Both outputs in one matrix product (a broadcast matmul would loop over them).
    return np.asarray((C.reshape(-1, L.shape[0]) @ L).reshape(2, T.shape[1], L.shape[1]), dtype=float)


@lru_cache(maxsize=4)
def _chain_layout(n_in: int) -> tuple[Array, Array]:
    """Where `_chained`'s map from lag rows to ``S`` has its entries, and what they are.

    Returns flat indices into ``M`` (shape (2, 2 + 4 n_in, 5 n_in)) and, for each, the index
    into ``[-theta, 1]`` of its value: ``d yhat_j / d a_1 = -(b_j1 q^-2 + b_j2 q^-3) u / A^2``,
    ``d yhat_j / d a_2 = -(b_j1 q^-3 + b_j2 q^-4) u / A^2``, ``d yhat_j / d b_jl = q^-l u / A``.
    """
    n_theta, n_lag = 2 + 4 * n_in, len(_LAGS) * n_in
    flat, source = [], []
    for j in range(2):
        for m in range(n_in):
            own = 2 + 4 * m + 2 * j  # one output does not depend on the other's numerator
            c = len(_LAGS) * m
            entries = [(0, c, own), (0, c + 1, own + 1), (1, c + 1, own), (1, c + 2, own + 1)]
            entries += [(own, c + 3, n_theta), (own + 1, c + 4, n_theta)]
            for row, col, src in entries:
                flat.append((j * n_theta + row) * n_lag + col)
                source.append(src)
    return np.array(flat), np.array(source)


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
    v = _filtered(theta, np.atleast_2d(u))
    S = _chained(theta, np.eye(theta.size), _lag_rows(v, _filtered(theta, v)))
    return _outputs(theta, v), S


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
    v = _filtered(theta, inputs)
    yhat = _outputs(theta, v)
    L = _lag_rows(v, _filtered(theta, v))  # what the sensitivities at theta are made of
    resid = mask.resid(y - yhat)
    var = np.maximum(mask.var(resid), 1e-300)
    iterations = 0
    for iterations in range(1, max_iter + 1):  # noqa: B007 - the count is returned
        T = _theta_jacobian(q, dt, amplifier_gain, free, tau)
        Sz = mask.rows(_chained(theta, T, L))  # d yhat / d (log q_free, tau)
        fresh = True
        normal, grad = _normal_equations(Sz, resid, var)
        step = np.linalg.solve(normal, grad).astype(float, copy=False)
        # Trust region: no coordinate moves by more than a factor e^0.5 in one step, so that a
        # start far from the optimum (or data the model cannot explain) cannot overflow.
        step *= min(1.0, 0.5 / max(float(np.max(np.abs(step[:n_free]), initial=0.0)), 1e-300))
        # Predicted decrease of the criterion, in units of chi^2: below tol the step is a tiny
        # fraction of a standard deviation, so take it and stop.
        if float(step @ grad) < tol:
            q, tau = _apply(q, tau, free, step)
            theta_end = _theta(q, dt, amplifier_gain, tau)
            yhat = _outputs(theta_end, _filtered(theta_end, inputs))
            resid = mask.resid(y - yhat)
            converged = True
            break
        cost = _cost(resid, var)
        for _ in range(20):  # halve the step until the criterion decreases
            q_new, tau_new = _apply(q, tau, free, step)
            theta_new = _theta(q_new, dt, amplifier_gain, tau_new)
            v_new = _filtered(theta_new, inputs)
            yhat_new = _outputs(theta_new, v_new)
            resid_new = mask.resid(y - yhat_new)
            if _cost(resid_new, var) <= cost:
                break
            step *= 0.5
        else:
            converged = True  # no decrease along the Gauss-Newton direction: at the optimum to precision
            break
        q, tau, theta, yhat, resid = q_new, tau_new, theta_new, yhat_new, resid_new
        # The accepted trial's filtered inputs are reused: one filter pass fewer per step.
        L = _lag_rows(v_new, _filtered(theta, v_new))
        fresh = False
        var = np.maximum(mask.var(resid), 1e-300)
    if not fresh:  # the iteration limit: the sensitivities of the last point, with the last Jacobian
        Sz = mask.rows(_chained(theta, T, L))
    # The information matrix of the last step; the final step moved q by far less than its std.
    bread = np.linalg.inv(normal)
    cov_z = bread @ _score_covariance(Sz, resid, var) @ bread
    n_p = 5 if tau is None else 6
    idx = np.flatnonzero(np.append(free, [True] * (n_p - 5)))
    scale = np.append(q, [1.0] * (n_p - 5))[idx]  # log coordinates for q, linear for tau
    cov = np.zeros((n_p, n_p))
    cov[np.ix_(idx, idx)] = cov_z * np.outer(scale, scale)
    cov_white = np.zeros((n_p, n_p))
    cov_white[np.ix_(idx, idx)] = bread * np.outer(scale, scale)
    return Refinement(
        q,
        cov,
        mask.var(resid),
        yhat,
        iterations,
        tau,
        _cost(resid, var),
        Sz.transpose(0, 2, 1),
        converged,
        observed,
        cov_white,
    )


def score_lags(n: int) -> int:
    """Lag window of `_score_covariance` for ``n`` samples: ``round(n^(1/3))``, 16 for 4000."""
    root: float = float(n) ** (1.0 / 3.0)
    return max(1, round(root))


def _score_covariance(Sz: Array, resid: Array, var: Array) -> Array:
    """Newey-West covariance of the score ``g = sum_k g(k)``, ``g(k) = sum_j Sz_j(k) r_j(k) / s_j^2``.

    ``Sz[j]`` are the sensitivities of output j in the fitted coordinates (``T' S_j`` for the
    ZOH map's Jacobian T), shape (2, p, n). ``M = sum_|l|<=L w_l sum_k g(k) g(k - l)'`` with the
    Bartlett taper ``w_l = 1 - |l| / (L + 1)`` (positive semi-definite) over
    ``L = score_lags(n)`` lags. Built from the per-sample score contributions, it holds for
    residuals that are correlated in time, between the outputs, or whose variance follows the
    signal (sampling jitter, quantisation); for white residuals its expectation is the
    information matrix. Missing samples contribute zeros.
    """
    n = Sz.shape[2]
    lags = score_lags(n)
    padded = np.zeros((Sz.shape[1], n + lags))
    g = padded[:, :n]
    np.multiply(Sz[0], resid[0] / var[0], out=g)
    for j in range(1, Sz.shape[0]):
        g += Sz[j] * (resid[j] / var[j])
    # The Bartlett-weighted sum of the lag products is (1 / (L + 1)) h h' for the moving sums
    # h(k) = g(k) + .. + g(k - L) over the full overlap: one product instead of L + 1.
    cs = np.cumsum(padded, axis=1)
    h = np.empty_like(cs)
    h[:, : lags + 1] = cs[:, : lags + 1]
    np.subtract(cs[:, lags + 1 :], cs[:, : -(lags + 1)], out=h[:, lags + 1 :])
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
        """Sensitivities ``S[j, m, k]`` with zeros at the missing samples of output j (in place)."""
        if self.observed is not None:
            S *= self.observed[:, None, :]
        return S

    def var(self, r: Array) -> Array:
        """Variance per output over the observed samples (``r`` is zero at the missing ones)."""
        if self.observed is None or self.count is None:
            dev = r - (r.sum(axis=1) / r.shape[1])[:, None]
            return np.asarray(_row_squares(dev) / r.shape[1], dtype=float)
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
    v = _filtered(theta, torque_shape)
    # Response of the outputs to the torque input at tau = 1: d yhat / d tau at tau = 0.
    ys = _outputs(np.concatenate([theta[:2], theta[6:10]]), v)
    resid = y - fit.yhat
    if fit.observed is not None:  # missing samples carry no information
        ys = np.where(fit.observed, ys, 0.0)
        resid = np.where(fit.observed, resid, 0.0)
    Sz = fit.sensitivity.transpose(0, 2, 1)  # (2, p, n), one contiguous row per coordinate
    info_qq = np.zeros((Sz.shape[1],) * 2)
    info_qt = np.zeros(Sz.shape[1])
    info_tt = grad = 0.0
    for j in range(2):
        w = 1.0 / max(float(fit.noise_var[j]), 1e-300)
        info_qq += w * (Sz[j] @ Sz[j].T)
        info_qt += w * (Sz[j] @ ys[j])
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
    return float(_row_squares(resid) @ (1.0 / var))


def _row_squares(x: Array) -> Array:
    """``sum_k x[j, k]^2`` per row, shape (n_rows,): one pass, no squared temporary."""
    return np.asarray(np.einsum("jk,jk->j", x, x), dtype=float)


def _normal_equations(Sz: Array, resid: Array, var: Array) -> tuple[Array, Array]:
    """Gauss-Newton normal equations in ``log q``: ``sum_j Sz_j Sz_j' / s_j^2`` and the gradient.

    ``Sz[j] = T' S_j`` are the sensitivities of output j in ``log q`` (`_chained`).
    """
    # One BLAS product per output (a batched matmul of transposed views is not one).
    normal = (Sz[0] @ Sz[0].T) / var[0] + (Sz[1] @ Sz[1].T) / var[1]
    grad = (Sz[0] @ resid[0]) / var[0] + (Sz[1] @ resid[1]) / var[1]
    return normal, grad

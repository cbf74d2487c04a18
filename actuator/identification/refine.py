"""Maximum-likelihood refinement on the identifiable physical set, from the SRIV solution.

The discrete model of SRIV has six free coefficients, the physics five (the speed numerator of the
ZOH model is tied to the rest). Gauss-Newton on ``log q``, ``q = [R, L, Ke, D/J, Kt/J]``, with the
output-error criterion ``sum_j |y_j - yhat_j(q)|^2 / s_j^2`` is the maximum-likelihood estimate for
white Gaussian sensor noise; started from the (consistent) SRIV solution it converges in a few
steps, and its inverse information matrix is the Cramer-Rao bound evaluated at the estimate.

Sensitivities come from the discrete transfer functions (``d yhat / d a_k = -q^-k yhat / A``,
``d yhat / d b_k = q^-k u / A``), chained with the Jacobian of the ZOH map from ``log q`` to the
discrete coefficients (`actuator.identification.zoh_map`). Both are linear in a few lags of
``u / A`` and ``u / A^2``, so the sensitivities in ``log q`` of output j are ``C_j L``: a small
coefficient matrix times five lag rows per input (`_chain`). Everything the iteration needs of
them is a product with ``L`` (`_Sensitivity`): the normal equations are ``C_j (L L') C_j'``, a
5 x 5 Gram matrix, and the sensitivities themselves are never formed. A Gauss-Newton step is one
compiled pass over the record (`actuator.identification.kernels.model_pass`: the filters, the
outputs, the residuals and the lag rows), at the line search's trial point, which is the next
step's point.

The covariance is the sandwich ``H^-1 M H^-1`` of the Gauss-Newton information ``H`` and the
Newey-West estimate ``M`` of the score's covariance from its per-sample contributions
(`_newey_west`). For white residuals ``E M = H`` and this is the Cramer-Rao bound at the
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

from actuator.identification.kernels import gram, model_pass, normal_equations, products, score_sums
from actuator.identification.small_linalg import inv, solve
from actuator.identification.zoh_map import theta as _theta
from actuator.identification.zoh_map import theta_jacobian as _theta_jacobian

__all__ = ["Refinement", "friction_score", "output_sensitivities", "refine"]

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]


@dataclass(frozen=True)
class _Pass:
    """The model at one point of the iteration: outputs, residuals, the sensitivities' lag rows
    and their moments (`actuator.identification.kernels.model_pass`)."""

    yhat: Array
    resid: Array
    lags: Array
    gram: Array
    lag_resid: Array
    stats: Array

    @property
    def var(self) -> Array:
        """Residual variance per output over its measured samples, shape (2,)."""
        count = np.maximum(self.stats[:, 0], 1.0)
        mean = self.stats[:, 1] / count
        return np.asarray(np.maximum(self.stats[:, 2] / count - mean * mean, 0.0), dtype=float)

    def cost(self, var: Array) -> float:
        """The weighted criterion ``sum_j |r_j|^2 / s_j^2`` for the variances ``var``."""
        return float(self.stats[:, 2] @ (1.0 / var))


def _pass(theta: Array, inputs: Array, y: Array, observed: Mask, want_lags: bool = True) -> _Pass:
    """One compiled pass at ``theta``: ``inputs`` shape (n_inputs, n); ``y`` zero where missing;
    ``observed`` (2, n) booleans."""
    b = np.ascontiguousarray(theta[2:].reshape(inputs.shape[0], 2, 2))  # [input m, output j, lag]
    return _Pass(*model_pass(float(theta[0]), float(theta[1]), b, inputs, y, observed, want_lags))


# The lags of the filtered inputs that the sensitivities are made of, per input: u/A^2 delayed
# by 2, 3, 4 samples (the a-coefficients' terms, -q^-k yhat/A, through the numerators) and u/A
# delayed by 1 and 2 (the b-coefficients' terms). `kernels.model_pass` writes them in this order.
_LAGS = ((1, 2), (1, 3), (1, 4), (0, 1), (0, 2))


def _chain(theta: Array, T: Array, n_in: int) -> Array:
    """The map from the lag rows to the sensitivities in the coordinates of ``T``, shape (2, p, 5 n_in).

    ``S[j, m, k] = d yhat_j(k) / d theta_m`` is never formed: ``d yhat / d a_1 = -q^-1 yhat / A``
    is ``-(b_1 q^-2 + b_2 q^-3) u / A^2`` (and likewise for ``a_2``, and for every input), so each
    output's sensitivities are one small coefficient matrix ``M_j`` times the lag rows ``L``
    (`_LAGS`). In the coordinates of ``T`` (the ZOH map's Jacobian: ``log q``) they are
    ``C_j L`` with ``C_j = T' M_j``; with ``T = I``, ``S`` itself. Everything the refinement
    needs of them is a product with ``L`` (`_Sensitivity`), so ``C`` is all that is kept.
    """
    return np.asarray(np.matmul(T.T, _lag_map(theta, n_in)), dtype=float)


def _lag_map(theta: Array, n_in: int) -> Array:
    """``M_j``, the sparse map from the lag rows to ``d yhat_j / d theta``, shape (2, len(theta), 5 n_in)."""
    flat, source = _chain_layout(n_in)
    M = np.zeros((2, theta.size, len(_LAGS) * n_in))
    M.ravel()[flat] = np.append(-theta, 1.0)[source]
    return M


@dataclass(frozen=True)
class _Sensitivity:
    """The output sensitivities ``Sz_j = C_j L`` in factored form, with the missing samples.

    ``C = T' M`` (2, p, 5 n_in) from `_chain` (``theta`` and ``T`` are kept for `_lag_map`),
    ``lags`` the lag rows ``L`` (5 n_in, n) and ``observed`` (2, n) booleans or None.
    ``gram[j] = L D_j L'`` (``D_j`` the samples of output j that were measured), so that
    ``sum_k Sz_j(k) Sz_j(k)' = C_j gram_j C_j'`` costs a 5 x 5 product.
    """

    C: Array
    lags: Array
    observed: Mask | None
    gram: Array
    theta: Array
    T: Array

    @classmethod
    def at(cls, C: Array, point: _Pass, observed: Mask | None, theta: Array, T: Array) -> _Sensitivity:
        """The sensitivities of the pass ``point`` at ``theta`` in the coordinates of ``T``."""
        return cls(C, point.lags, observed, point.gram, theta, T)

    def information(self, weights: Array) -> Array:
        """``sum_j w_j Sz_j Sz_j'``, shape (p, p)."""
        C = self.C
        return np.asarray(
            weights[0] * (C[0] @ self.gram[0] @ C[0].T) + weights[1] * (C[1] @ self.gram[1] @ C[1].T)
        )

    def combine(self, lag_x: Array, weights: Array) -> Array:
        """``sum_j w_j C_j lag_x[:, j]``: ``sum_j w_j Sz_j x_j`` from the lag products ``L x'``."""
        return np.asarray(weights[0] * (self.C[0] @ lag_x[:, 0]) + weights[1] * (self.C[1] @ lag_x[:, 1]))

    def times(self, x: Array, weights: Array) -> Array:
        """``sum_j w_j Sz_j x_j``, shape (p,), for series ``x`` (2, n) that are zero where missing."""
        return self.combine(products(self.lags, np.ascontiguousarray(x), np.empty(0)), weights)

    def score_covariance(self, resid: Array, weights: Array) -> Array:
        """Newey-West covariance of the score ``sum_k sum_j w_j Sz_j(k) r_j(k)``, shape (p, p).

        The per-sample score and its moving sums are one compiled pass (`kernels.score_sums`),
        taken in the coordinates of ``theta`` through the sparse ``M_j`` (a dozen products per
        sample instead of fifty) and brought to those of ``T`` after: see `_newey_west`.
        """
        span = score_lags(self.lags.shape[1])
        M = _lag_map(self.theta, self.lags.shape[0] // len(_LAGS))
        h = score_sums(M, self.lags, np.ascontiguousarray(resid), np.asarray(weights, dtype=float), span)
        return np.asarray(self.T.T @ gram(h, np.empty(0)) @ self.T / (span + 1.0), dtype=float)

    def dense(self) -> Array:
        """``Sz`` itself, shape (2, p, n), zero at the missing samples."""
        S = np.matmul(self.C, self.lags)
        if self.observed is not None:
            S *= self.observed[:, None, :]
        return np.asarray(S, dtype=float)


@lru_cache(maxsize=4)
def _chain_layout(n_in: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Where `_chain`'s map from lag rows to ``S`` has its entries, and what they are.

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
    u = np.ascontiguousarray(np.atleast_2d(np.asarray(u, dtype=float)))
    n_in = (theta.size - 2) // 4
    at = _pass(theta, u, np.zeros((2, u.shape[1])), np.ones((2, u.shape[1]), dtype=bool))
    S = np.matmul(_chain(theta, np.eye(theta.size), n_in), at.lags)
    return at.yhat, np.asarray(S, dtype=float)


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
    factors : optional
        The sensitivities ``d yhat_j / d log q_free`` at (very nearly) the optimum in factored
        form, for score tests (`sensitivity` is them as an array).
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
    factors: _Sensitivity | None = None
    converged: bool = True
    observed: Mask | None = None
    covariance_white: Array | None = None

    @property
    def sensitivity(self) -> Array | None:
        """``d yhat_j / d log q_free`` (and ``tau``) at (very nearly) the optimum, shape (2, n, n_free)."""
        return None if self.factors is None else self.factors.dense().transpose(0, 2, 1)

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
    # Contiguous arrays: the compiled passes are compiled (and cached) for that layout only.
    inputs = np.ascontiguousarray(
        np.atleast_2d(u) if torque_shape is None else np.vstack([u, torque_shape]), dtype=float
    )
    y = np.ascontiguousarray(y, dtype=float)
    observed: Mask | None = np.isfinite(y)
    assert observed is not None
    if observed.all():
        observed = None
    else:
        y = np.where(observed, y, 0.0)
    seen = np.ones(y.shape, dtype=bool) if observed is None else observed
    tau = None if torque_shape is None else 0.0
    q = np.asarray(q0, dtype=float).copy()
    n_free = int(np.count_nonzero(free))
    n_in = inputs.shape[0]
    converged = False
    theta = _theta(q, dt, amplifier_gain, tau)
    at = _pass(theta, inputs, y, seen)  # the lag rows are what the sensitivities at theta are made of
    end = at  # the pass at the point reached: at, or the final step from it
    var = np.maximum(at.var, 1e-300)
    iterations = 0
    for iterations in range(1, max_iter + 1):  # noqa: B007 - the count is returned
        T = _theta_jacobian(q, dt, amplifier_gain, free, tau)
        # d yhat / d (log q_free, tau) and the normal equations, from the pass's moments
        C, normal, grad = normal_equations(theta, T, *_chain_layout(n_in), at.gram, at.lag_resid, 1.0 / var)
        sens = _Sensitivity.at(C, at, observed, theta, T)
        fresh = True
        step = solve(normal, grad)
        # Trust region: no coordinate moves by more than a factor e^0.5 in one step, so that a
        # start far from the optimum (or data the model cannot explain) cannot overflow.
        step *= min(1.0, 0.5 / max(float(np.max(np.abs(step[:n_free]), initial=0.0)), 1e-300))
        # Predicted decrease of the criterion, in units of chi^2: below tol the step is a tiny
        # fraction of a standard deviation, so take it and stop.
        if float(step @ grad) < tol:
            q, tau = _apply(q, tau, free, step)
            end = _pass(_theta(q, dt, amplifier_gain, tau), inputs, y, seen, want_lags=False)
            converged = True
            break
        cost = at.cost(var)
        for _ in range(20):  # halve the step until the criterion decreases
            q_new, tau_new = _apply(q, tau, free, step)
            theta_new = _theta(q_new, dt, amplifier_gain, tau_new)
            trial = _pass(theta_new, inputs, y, seen)
            if trial.cost(var) <= cost:
                break
            step *= 0.5
        else:
            converged = True  # no decrease along the Gauss-Newton direction: at the optimum to precision
            break
        q, tau, theta, at = q_new, tau_new, theta_new, trial
        end = at
        fresh = False
        var = np.maximum(at.var, 1e-300)
    if not fresh:  # the iteration limit: the sensitivities of the last point, with the last Jacobian
        sens = _Sensitivity.at(_chain(theta, T, n_in), at, observed, theta, T)
    # The information matrix of the last step; the final step moved q by far less than its std.
    bread = inv(normal)
    cov_z = bread @ sens.score_covariance(end.resid, 1.0 / var) @ bread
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
        end.var,
        end.yhat,
        iterations,
        tau,
        end.cost(var),
        sens,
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
    ZOH map's Jacobian T), shape (2, p, n); missing samples contribute zeros. See `_newey_west`.
    """
    g = Sz[0] * (resid[0] / var[0])
    for j in range(1, Sz.shape[0]):
        g += Sz[j] * (resid[j] / var[j])
    return _newey_west(g)


def _newey_west(g: Array) -> Array:
    """Newey-West covariance of ``sum_k g(k)`` from the per-sample scores ``g`` (p, n).

    ``M = sum_|l|<=L w_l sum_k g(k) g(k - l)'`` with the Bartlett taper ``w_l = 1 - |l| / (L + 1)``
    (positive semi-definite) over ``L = score_lags(n)`` lags. Built from the per-sample score
    contributions, it holds for residuals that are correlated in time, between the outputs, or
    whose variance follows the signal (sampling jitter, quantisation); for white residuals its
    expectation is the information matrix.
    """
    lags = score_lags(g.shape[1])
    # The Bartlett-weighted sum of the lag products is (1 / (L + 1)) h h' for the moving sums
    # h(k) = g(k) + .. + g(k - L) over the full overlap: one product instead of L + 1.
    p, n = g.shape
    h = score_sums(np.eye(p)[None], np.ascontiguousarray(g), np.ones((1, n)), np.ones(1), lags)
    return np.asarray(gram(h, np.empty(0)) / (lags + 1.0), dtype=float)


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
    sens = fit.factors
    if sens is None:
        raise ValueError("the fit carries no sensitivities")
    theta = _theta(fit.q, dt, amplifier_gain, 1.0)
    seen = np.ones((2, torque_shape.size), dtype=bool) if fit.observed is None else fit.observed
    # Response of the outputs to the torque input at tau = 1: d yhat / d tau at tau = 0.
    torque = np.concatenate([theta[:2], theta[6:10]])
    # Against zero outputs the pass's residuals are -ys, zero at the missing samples (which carry
    # no information), and its squares sum_k ys_j(k)^2 over the measured ones.
    shape = np.ascontiguousarray(torque_shape, dtype=float)[None, :]
    response = _pass(torque, shape, np.zeros((2, torque_shape.size)), seen, want_lags=False)
    ys = -response.resid
    resid = y - fit.yhat
    if fit.observed is not None:
        resid = np.where(fit.observed, resid, 0.0)
    w = 1.0 / np.maximum(fit.noise_var, 1e-300)
    info_qq = sens.information(w)
    info_qt = sens.times(ys, w)
    info_tt = float(w @ response.stats[:, 2])
    grad = float(w @ np.einsum("jk,jk->j", ys, resid))
    schur = info_tt - float(info_qt @ solve(info_qq, info_qt))
    return grad**2 / max(schur, 1e-300)


def _apply(q: Array, tau: float | None, free: Array, step: Array) -> tuple[Array, float | None]:
    """A step in ``(log q_free, tau)``."""
    q_new = q.copy()
    n_free = int(np.count_nonzero(free))
    q_new[free] *= np.exp(step[:n_free])
    return q_new, (None if tau is None else tau + float(step[n_free]))

"""Frozen SRIV of analysis version 2 before the speed work (the oracle of test_reference.py).

Simplified Refined Instrumental Variable (SRIV) estimation, Young (1985).

For one input and several outputs that share one denominator (single-input, multi-output)::

    y_j(k) = B_j(q^-1) / A(q^-1) u(k) + e_j(k),      e_j white with variance s_j^2
    A = 1 + a_1 q^-1 + ... + a_na q^-na,    B_j = b_j1 q^-nk + ... + b_jnb q^-(nk+nb-1)

The estimate starts from least squares (ARX) and iterates: prefilter u and every y_j with the
current 1/A; take instruments from the auxiliary model x_j = B_j/A u (noise-free, so uncorrelated
with e_j); solve the instrumental-variable normal equations with each output weighted by
1/s_j^2; reflect unstable roots of A into the unit circle; stop when the parameters stop changing.

Missing output samples (NaN: lost frames) are not interpolated. ARX leaves out every equation
that involves one. SRIV must filter the outputs through 1/A, which needs every sample, so a
missing y_j(k) enters the prefilter as the auxiliary-model output x_j(k) of the previous
iteration, a function of u only (the E-step of EM, not an interpolation of the data); the
equations whose target is missing are left out, and the noise variances come from the observed
samples. SRIV is the start of the maximum-likelihood refinement (`actuator.identification.refine`), which uses
the observed samples only.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

__all__ = ["SrivResult", "arx", "sriv"]

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]


@dataclass(frozen=True)
class SrivResult:
    """Result of `sriv` (and of `arx`, with ``iterations = 0``).

    Attributes
    ----------
    a : ndarray, shape (na,)
        Denominator coefficients ``[a_1 .. a_na]``.
    b : ndarray, shape (n_outputs, nb)
        Numerator coefficients per output.
    covariance : ndarray, shape (na + n_outputs nb, na + n_outputs nb)
        Estimated covariance of ``theta = [a, b.ravel()]``.
    noise_var : ndarray, shape (n_outputs,)
        Variance of the output-error residuals per output.
    iterations : int
        IV iterations performed.
    converged : bool
        Whether the relative parameter change fell below the tolerance.
    """

    a: Array
    b: Array
    covariance: Array
    noise_var: Array
    iterations: int
    converged: bool

    @property
    def theta(self) -> Array:
        """Parameter vector ``[a_1 .. a_na, b_11 .. b_1nb, b_21 ..]``."""
        return np.concatenate([self.a, self.b.ravel()])


def _lags(x: Array, first: int, count: int, out: Array | None = None) -> Array:
    """Rows ``x(k - first) .. x(k - first - count + 1)``, zero before the start (from rest).

    Returns shape (count, n): rows, so that each lag is a contiguous copy.
    """
    n = x.size
    if out is None:
        out = np.empty((count, n))
    for c in range(count):
        lag = first + c
        out[c, :lag] = 0.0
        out[c, lag:] = x[: n - lag]
    return out


@lru_cache(maxsize=16)
def _layout(na: int, nb: int, n_out: int) -> tuple[tuple[Any, Any, Any, Array, Array, int], ...]:
    """Index arrays that pick each output's IV blocks out of the Gram matrix of `_solve`.

    Per output: (theta block, psi x phi block, psi x psi block, theta indices, psi rows, target).
    """
    width = 2 * na + 1
    out = []
    for j in range(n_out):
        c = nb + j * width
        psi = np.r_[c : c + na, 0:nb]  # instrument: aux-model lags, input lags
        phi = np.r_[c + na : c + 2 * na, 0:nb]  # regressor: output lags, input lags
        idx = np.r_[0:na, na + j * nb : na + (j + 1) * nb]
        out.append((np.ix_(idx, idx), np.ix_(psi, phi), np.ix_(psi, psi), idx, psi, c + 2 * na))
    return tuple(out)


@lru_cache(maxsize=16)
def _signs(na: int, nb: int, n_out: int) -> Array:
    """+1 for the input lags, -1 for the output lags, +1 for the targets, in `_solve`'s order."""
    block = np.r_[-np.ones(2 * na), 1.0]
    return np.concatenate([np.ones(nb), np.tile(block, n_out)])


def _solve(
    uf: Array, yf: Array, xf: Array, weights: Array, na: int, nb: int, nk: int, rows: Mask | None = None
) -> tuple[Array, Array]:
    """Weighted IV solution and the information matrix of the instruments.

    For output j the regressor is ``phi_j = [-yf_j(k-1..na), uf(k-nk..)]`` and the instrument
    ``psi_j`` the same with the auxiliary-model output ``xf_j``. The numerator columns of the other
    outputs are zero, so only the compact blocks are needed; all of them come from one Gram matrix
    of the series ``[uf lags, (-xf_j lags, -yf_j lags, yf_j) for each j]``; ``rows`` (boolean,
    shape (n,)) keeps only some equations (samples) in it.
    """
    n_out = yf.shape[0]
    p = na + n_out * nb
    width = 2 * na + 1
    K = np.empty((nb + n_out * width, uf.size))
    _lags(uf, nk, nb, K[:nb])
    for j in range(n_out):
        c = nb + j * width
        _lags(xf[j], 1, na, K[c : c + na])
        _lags(yf[j], 1, na, K[c + na : c + 2 * na])
        K[c + 2 * na] = yf[j]
    if rows is not None:
        K[:, ~rows] = 0.0
    G = K @ K.T
    sign = _signs(na, nb, n_out)  # the output lags enter the regressors negated
    G *= np.multiply.outer(sign, sign)
    lhs = np.zeros((p, p))
    rhs = np.zeros(p)
    info = np.zeros((p, p))
    for (block, cross, auto, idx, psi, target), w in zip(_layout(na, nb, n_out), weights, strict=True):
        lhs[block] += w * G[cross]
        rhs[idx] += w * G[psi, target]
        info[block] += w * G[auto]
    return np.linalg.solve(lhs, rhs), info


def _stabilise(a: Array) -> Array:
    """Reflect roots of ``1 + a_1 z^-1 + ..`` outside the unit circle to their inverses."""
    if a.size == 2 and abs(a[1]) < 1.0 and abs(a[0]) < 1.0 + a[1]:
        return a  # Jury's test: a second-order denominator with both roots inside
    roots = np.roots(np.concatenate([[1.0], a]))
    outside = np.abs(roots) >= 1.0
    if not outside.any():
        return a
    roots[outside] = 1.0 / np.conj(roots[outside])
    return np.real(np.poly(roots))[1:]


def arx(u: Array, y: Array, na: int = 2, nb: int = 2, nk: int = 1) -> SrivResult:
    """Linear least-squares (equation-error, ARX) estimate with a common denominator.

    Biased when the noise is on the outputs (it is correlated with the lagged outputs in the
    regressors); it is the start of `sriv` and the comparison that shows what SRIV removes.

    Parameters
    ----------
    u : ndarray, shape (n,)
        Input.
    y : ndarray, shape (n_outputs, n)
        Outputs.
    na, nb, nk : int
        Denominator order, numerator length and input delay [samples].

    Outputs may hold NaN (missing samples): the equations that involve one are left out.
    """
    u = np.asarray(u, dtype=float)
    ys = np.atleast_2d(np.asarray(y, dtype=float))
    n_out = ys.shape[0]
    observed = np.isfinite(ys)
    rows = None
    if not observed.all():
        ys = np.where(observed, ys, 0.0)
        # Equation k uses y_j(k) and y_j(k - 1 .. k - na) of every output.
        usable = observed.all(axis=0)
        rows = usable.copy()
        for lag in range(1, na + 1):
            rows[lag:] &= usable[:-lag]
    weights = 1.0 / np.maximum(_observed_var(ys, observed), 1e-300)
    theta, info = _solve(u, ys, ys, weights, na, nb, nk, rows)
    a, b = theta[:na], theta[na:].reshape(n_out, nb)
    noise_var = _observed_var(ys - _simulate(a, b, u, nk), observed)
    cov = np.linalg.inv(info).astype(float, copy=False) * float(np.mean(noise_var * weights))
    return SrivResult(a, b, cov, noise_var, 0, True)


def _observed_var(x: Array, observed: Mask) -> Array:
    """Variance of each row over its observed samples, shape (n_rows,)."""
    if observed.all():
        return np.asarray(x.var(axis=1), dtype=float)
    count = np.maximum(observed.sum(axis=1), 1)
    xm = np.where(observed, x, 0.0)
    mean = xm.sum(axis=1) / count
    dev = np.where(observed, x - mean[:, None], 0.0)
    return np.asarray((dev**2).sum(axis=1) / count, dtype=float)


def _simulate(a: Array, b: Array, u: Array, nk: int) -> Array:
    """Noise-free outputs of the model from rest, shape (n_outputs, n)."""
    return _fir(b, signal.lfilter([1.0], np.concatenate([[1.0], a]), u), nk)


def _fir(b: Array, v: Array, nk: int) -> Array:
    """``sum_l b_j[l] v(k - nk - l)`` for every output j: the numerators applied to ``v = u/A``."""
    return b @ _lags(v, nk, b.shape[1])


def sriv(
    u: Array,
    y: Array,
    na: int = 2,
    nb: int = 2,
    nk: int = 1,
    *,
    max_iter: int = 30,
    tol: float = 1e-6,
) -> SrivResult:
    """SRIV estimate of a single-input, multi-output model with one denominator.

    Parameters
    ----------
    u : ndarray, shape (n,)
        Input (any unit) from rest.
    y : ndarray, shape (n_outputs, n)
        Outputs, each with white measurement noise; NaN marks a missing sample.
    na : int
        Denominator order.
    nb : int
        Numerator coefficients per output.
    nk : int
        Pure delay [samples]; 1 for a strictly proper system sampled through a ZOH.
    max_iter : int
        Upper bound on the IV iterations.
    tol : float
        Convergence when ``max |d theta| / max |theta|`` falls below this.

    Returns
    -------
    SrivResult
        The converged model, the covariance ``(sum_j psi_j' psi_j / s_j^2)^-1`` of its parameters,
        and the number of iterations.

    Examples
    --------
    A first-order system ``y = 0.5 q^-1 / (1 - 0.8 q^-1) u`` without noise is recovered exactly:

    >>> import numpy as np
    >>> from scipy import signal
    >>> u = np.random.default_rng(0).standard_normal(500)
    >>> y = signal.lfilter([0, 0.5], [1, -0.8], u)
    >>> r = sriv(u, y[None, :], na=1, nb=1)
    >>> np.round(r.theta, 9).tolist()
    [-0.8, 0.5]
    """
    u = np.asarray(u, dtype=float)
    ys = np.atleast_2d(np.asarray(y, dtype=float))
    n_out = ys.shape[0]
    start = arx(u, ys, na, nb, nk)
    a, b = _stabilise(start.a), start.b
    observed = np.isfinite(ys)
    complete = bool(observed.all())
    rows = None if complete else observed.all(axis=0)
    measured = ys if complete else np.where(observed, ys, 0.0)
    theta = np.concatenate([a, b.ravel()])
    converged = False
    iterations = 0
    info = np.eye(theta.size)
    for iterations in range(1, max_iter + 1):  # noqa: B007 - the count is returned
        den = np.concatenate([[1.0], a])
        # One denominator for all outputs: x_j = B_j (u/A) and the prefiltered x_j = B_j (u/A^2).
        uf = signal.lfilter([1.0], den, u)
        uff = signal.lfilter([1.0], den, uf)
        xs = _fir(b, uf, nk)
        xf = _fir(b, uff, nk)
        if not complete:
            ys = np.where(observed, measured, xs)  # missing samples from the auxiliary model
        yf = signal.lfilter([1.0], den, ys, axis=1)
        weights = 1.0 / np.maximum(_observed_var(ys - xs, observed), 1e-300)
        new, info = _solve(uf, yf, xf, weights, na, nb, nk, rows)
        new = np.concatenate([_stabilise(new[:na]), new[na:]])
        change = np.max(np.abs(new - theta)) / max(np.max(np.abs(new)), 1e-300)
        theta = new
        a, b = new[:na], new[na:].reshape(n_out, nb)
        if change < tol:
            converged = True
            break
    xs = _simulate(a, b, u, nk)
    noise_var = _observed_var(measured - xs, observed)
    return SrivResult(a, b, np.linalg.inv(info).astype(float, copy=False), noise_var, iterations, converged)

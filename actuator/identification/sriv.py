"""Simplified Refined Instrumental Variable (SRIV) estimation, Young (1985).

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

Each iteration's filters run in one compiled pass over the record (`kernels.sriv_pass`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from actuator.identification.kernels import (
    allpole,
    iv_blocks,
    observed_var,
    sriv_pass,
    window_products,
)
from actuator.identification.small_linalg import inv, solve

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


@lru_cache(maxsize=16)
def _layout(na: int, nb: int, nk: int, n_out: int) -> _Layout:
    """Where everything of `_Workspace.solve` comes from, computed once per model structure."""
    return _Layout(na, nb, nk, n_out)


class _Layout:
    """Index maps of the weighted IV normal equations (one model structure).

    The lag matrix K has the rows ``[uf lags nk.., (xf_j lags 1..na, yf_j lags 1..na, yf_j) for
    each output j]``; its Gram matrix G holds every product the equations need. For output j the
    regressor is ``phi_j = [-yf_j lags, uf lags]`` and the instrument ``psi_j`` the same with the
    auxiliary-model output ``xf_j``; the numerator columns of the other outputs are zero, so only
    compact blocks are needed. They are gathered from G by flat index maps, with a sign for the
    output lags (which enter the regressors negated), so that every output's contribution is one
    fancy index and the weighted sum over outputs one product.
    """

    def __init__(self, na: int, nb: int, nk: int, n_out: int) -> None:
        width = 2 * na + 1
        rows = nb + n_out * width
        p = na + n_out * nb
        self.na, self.nb, self.nk = na, nb, nk
        self.pad = max(na, nk + nb - 1)
        series, delays = [0] * nb, list(range(nk, nk + nb))
        for j in range(n_out):
            x, y = 1 + 2 * j, 2 + 2 * j  # the auxiliary model's and the measured output's rows
            series += [x] * na + [y] * na + [y]
            delays += [*range(1, na + 1), *range(1, na + 1), 0]
        # Row r of K is the window of the padded series[r] that starts at offset[r].
        self.series = np.array(series)
        self.offset = self.pad - np.array(delays)
        sign = np.concatenate([np.ones(nb), np.tile(np.r_[-np.ones(2 * na), 1.0], n_out)])
        zero = rows * rows  # index of an appended zero: entries a block does not fill
        cross = np.full((n_out, p, p), zero)
        auto = np.full((n_out, p, p), zero)
        target = np.full((n_out, p), zero)
        for j in range(n_out):
            c = nb + j * width
            psi = np.r_[c : c + na, 0:nb]  # instrument: aux-model lags, input lags
            phi = np.r_[c + na : c + 2 * na, 0:nb]  # regressor: output lags, input lags
            idx = np.r_[0:na, na + j * nb : na + (j + 1) * nb]
            cross[j][np.ix_(idx, idx)] = psi[:, None] * rows + phi[None, :]
            auto[j][np.ix_(idx, idx)] = psi[:, None] * rows + psi[None, :]
            target[j][idx] = psi * rows + c + 2 * na
        signs = np.append(np.multiply.outer(sign, sign).ravel(), 0.0)
        self.p = p
        self.gather = np.hstack([cross.reshape(n_out, -1), auto.reshape(n_out, -1), target])
        self.gather_sign = signs[self.gather]
        # The distinct entries of G that the gather reads (41 of 78 for the two-output model of
        # the analysis), computed one by one (`kernels.window_products`), and where each goes.
        needed = np.unique(self.gather[self.gather < zero])
        row, col = np.divmod(needed, rows)
        pair, where = np.unique(np.minimum(row, col) * rows + np.maximum(row, col), return_inverse=True)
        self.first, self.second = np.divmod(pair, rows)
        self.needed, self.entry = needed, where.ravel()
        self.size = rows * rows


class _Workspace:
    """The padded series of one `sriv` (or `arx`) call, reused by every iteration.

    Row 0 holds uf, rows 1, 3, .. the prefiltered auxiliary-model outputs xf_j, rows 2, 4, .. the
    prefiltered outputs yf_j, each after ``pad`` zeros (the system starts from rest). Every lag
    is then a window of this one array, and every entry of the lag matrix's Gram matrix a dot
    product of two windows (`kernels.window_products`): the lag matrix is never copied.
    """

    def __init__(self, n: int, na: int, nb: int, nk: int, n_out: int) -> None:
        self.layout = _layout(na, nb, nk, n_out)
        self.pad = self.layout.pad
        self.padded = np.zeros((1 + 2 * n_out, self.pad + n))
        self.n = n

    def solve(self, weights: Array, rows: Mask | None = None) -> tuple[Array, Array]:
        """Weighted IV solution and the information matrix of the instruments.

        ``weights`` are ``1/s_j^2`` per output; ``rows`` (boolean, shape (n,)) keeps only some
        equations (samples).
        """
        lay = self.layout
        weight = np.empty(0) if rows is None else rows.astype(float)
        products = window_products(self.padded, lay.series, lay.offset, self.n, lay.first, lay.second, weight)
        # One gather for all three: [lhs blocks, information blocks, right-hand sides] per output.
        blocks = iv_blocks(products, lay.needed, lay.entry, lay.size, lay.gather, lay.gather_sign, weights)
        p = lay.p
        lhs, info = blocks[: p * p].reshape(p, p), blocks[p * p : 2 * p * p].reshape(p, p)
        rhs = blocks[2 * p * p :]
        return solve(lhs, rhs), info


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
    # Contiguous arrays: the compiled passes are compiled (and cached) for that layout only.
    u = np.ascontiguousarray(u, dtype=float)
    ys = np.ascontiguousarray(np.atleast_2d(np.asarray(y, dtype=float)))
    n_out = ys.shape[0]
    observed = np.isfinite(ys)
    if not observed.all():
        ys = np.where(observed, ys, 0.0)
    work = _Workspace(u.size, na, nb, nk, n_out)
    a, b, info, weights = _arx(work, u, ys, observed)
    noise_var = _observed_var(ys - _simulate(a, b, u, nk), observed)
    cov = inv(info) * float(np.mean(noise_var * weights))
    return SrivResult(a, b, cov, noise_var, 0, True)


def _arx(work: _Workspace, u: Array, ys: Array, observed: Mask) -> tuple[Array, Array, Array, Array]:
    """`arx` without its residuals: ``(a, b, information, weights)``; ``ys`` is zero where missing."""
    rows: Mask | None = None
    if not observed.all():
        # Equation k uses y_j(k) and y_j(k - 1 .. k - na) of every output.
        usable: Mask = np.asarray(observed.all(axis=0))
        rows = usable.copy()
        for lag in range(1, work.layout.na + 1):
            rows[lag:] &= usable[:-lag]
    weights = 1.0 / np.maximum(_observed_var(ys, observed, rows is None), 1e-300)
    series = work.padded[:, work.pad :]
    series[0] = u
    series[1::2] = ys  # least squares: the outputs are their own instruments
    series[2::2] = ys
    theta, info = work.solve(weights, rows)
    na = work.layout.na
    return theta[:na], theta[na:].reshape(ys.shape[0], -1), info, weights


def _observed_var(x: Array, observed: Mask, complete: bool | None = None) -> Array:
    """Variance of each row over its observed samples, shape (n_rows,) (`kernels.observed_var`).

    ``complete`` (that every sample is observed) is accepted for the callers that know it.
    """
    return observed_var(x, observed)


def _simulate(a: Array, b: Array, u: Array, nk: int) -> Array:
    """Noise-free outputs of the model from rest, shape (n_outputs, n)."""
    v = allpole(u[None, :], np.ascontiguousarray(a))[0]
    out = np.zeros((b.shape[0], u.size))
    for lag in range(b.shape[1]):  # sum_l b_j[l] v(k - nk - l): the numerators applied to u/A
        out[:, nk + lag :] += np.multiply.outer(b[:, lag], v[: u.size - nk - lag])
    return out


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
    # Contiguous arrays: the compiled passes are compiled (and cached) for that layout only.
    u = np.ascontiguousarray(u, dtype=float)
    ys = np.ascontiguousarray(np.atleast_2d(np.asarray(y, dtype=float)))
    n_out = ys.shape[0]
    observed = np.isfinite(ys)
    complete = bool(observed.all())
    rows = None if complete else observed.all(axis=0)
    measured = ys if complete else np.where(observed, ys, 0.0)
    work = _Workspace(u.size, na, nb, nk, n_out)
    a, b, _, _ = _arx(work, u, measured, observed)
    a = _stabilise(a)
    theta = np.concatenate([a, b.ravel()])
    converged = False
    iterations = 0
    info = np.eye(theta.size)
    for iterations in range(1, max_iter + 1):  # noqa: B007 - the count is returned
        # One compiled pass: x_j = B_j (u/A), the missing samples of y_j from it, and the
        # prefiltered series u/A, B_j (u/A^2) and y_j/A into the workspace.
        noise_var = sriv_pass(u, measured, observed, a, b, nk, work.padded)
        weights = 1.0 / np.maximum(noise_var, 1e-300)
        new, info = work.solve(weights, rows)
        new = np.concatenate([_stabilise(new[:na]), new[na:]])
        change = np.max(np.abs(new - theta)) / max(np.max(np.abs(new)), 1e-300)
        theta = new
        a, b = new[:na], new[na:].reshape(n_out, nb)
        if change < tol:
            converged = True
            break
    # The noise of the converged model: one more pass (it also rewrites the workspace, unused now).
    noise_var = sriv_pass(u, measured, observed, a, b, nk, work.padded)
    return SrivResult(a, b, inv(info), noise_var, iterations, converged)

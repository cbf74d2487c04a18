"""The estimators' passes over a record, compiled (numba): the loops numpy cannot fuse.

A second-order recursion such as ``v(k) = u(k) - a1 v(k-1) - a2 v(k-2)`` is serial, so numpy can
only hand it to ``scipy.signal.lfilter`` one filter at a time, with every intermediate series
written out and read back for the next step. Here one loop over the samples runs every filter of
a pass (``u / A``, ``u / A^2``, ``y / A``, the numerators) with the lags held in registers, and
writes only what the caller needs, down to the sums the next step needs. Beside the passes: the
closed-form ZOH map and its complex-step Jacobian on scalars (`zoh_theta`, `zoh_jacobian`), the
small algebra of each step (`normal_equations`, `iv_blocks`) and the raw signals' summary for the
acceptance rules (`signal_summary`). The arithmetic is the estimators' own, so the results are
theirs to rounding (`tests/actuator/identification/test_reference.py` holds them to the frozen
numpy code, `test_kernels.py` each kernel to lfilter and numpy).

Compiled on first use and cached beside this file (``__pycache__``, or ``NUMBA_CACHE_DIR``), so a
process pays the compilation once per machine, not once per start.
"""

from __future__ import annotations

import cmath

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "allpole",
    "gram",
    "iv_blocks",
    "model_pass",
    "normal_equations",
    "observed_var",
    "products",
    "residual_var",
    "score_sums",
    "signal_summary",
    "sriv_pass",
    "window_products",
    "zoh_jacobian",
    "zoh_theta",
]

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@_jit
def allpole(x: Array, a: Array) -> Array:  # pragma: no cover - compiled
    """``x / A`` row by row, ``A = 1 + a_1 q^-1 + .. + a_na q^-na``, from rest.

    Parameters
    ----------
    x : ndarray, shape (rows, n)
        Series to filter (any unit).
    a : ndarray, shape (na,)
        Denominator coefficients after the leading 1.
    """
    rows, n = x.shape
    na = a.size
    out = np.empty((rows, n))
    for r in range(rows):
        for k in range(n):
            acc = x[r, k]
            for lag in range(1, min(na, k) + 1):
                acc -= a[lag - 1] * out[r, k - lag]
            out[r, k] = acc
    return out


_fast = numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
_BLOCK = 256  # samples per block of the products: a few rows of 256 doubles fit in the L1 cache


@_fast
def products(x: Array, z: Array, weight: Array) -> Array:  # pragma: no cover - compiled
    """``out[a, c] = sum_k x[a, k] z[c, k] weight[k]`` (``weight`` empty: all 1), shape (rx, rz).

    Each entry is one dot product that the compiler vectorises (fastmath: the sum may be
    reassociated); for these skinny shapes (5 rows of 4,000 samples) that is several times
    faster than a BLAS product.
    """
    rx, n = x.shape
    rz = z.shape[0]
    out = np.zeros((rx, rz))
    weighted = weight.size > 0
    # In blocks of samples that stay in the L1 cache while every entry takes its share.
    for start in range(0, n, _BLOCK):
        stop = min(start + _BLOCK, n)
        for a in range(rx):
            for c in range(rz):
                acc = 0.0
                if weighted:
                    for k in range(start, stop):
                        acc += x[a, k] * z[c, k] * weight[k]
                else:
                    for k in range(start, stop):
                        acc += x[a, k] * z[c, k]
                out[a, c] += acc
    return out


@_fast
def gram(x: Array, weight: Array) -> Array:  # pragma: no cover - compiled
    """``sum_k x[:, k] x[:, k]' weight[k]`` (``weight`` empty: all 1), shape (rows, rows).

    `products` of ``x`` with itself, each distinct entry once.
    """
    rows, n = x.shape
    out = np.zeros((rows, rows))
    weighted = weight.size > 0
    for start in range(0, n, _BLOCK):
        stop = min(start + _BLOCK, n)
        for a in range(rows):
            for c in range(a, rows):
                acc = 0.0
                if weighted:
                    for k in range(start, stop):
                        acc += x[a, k] * x[c, k] * weight[k]
                else:
                    for k in range(start, stop):
                        acc += x[a, k] * x[c, k]
                out[a, c] += acc
    for a in range(rows):
        for c in range(a):
            out[a, c] = out[c, a]
    return out


@_jit
def model_pass(
    a1: float, a2: float, b: Array, inputs: Array, y: Array, observed: Mask, want_lags: bool
) -> tuple[Array, Array, Array, Array, Array, Array]:  # pragma: no cover - compiled
    """Outputs, residuals and the sensitivities' moments of the two-output second-order model.

    For each input m, ``v_m = inputs_m / A`` and ``w_m = v_m / A``; the outputs are
    ``yhat_j(k) = sum_m b[m, j, 0] v_m(k-1) + b[m, j, 1] v_m(k-2)``.

    Parameters
    ----------
    a1, a2 : float
        Denominator ``A = 1 + a1 q^-1 + a2 q^-2``.
    b : ndarray, shape (n_inputs, 2, 2)
        Numerators ``[input, output, lag]``.
    inputs : ndarray, shape (n_inputs, n)
        The model's inputs.
    y : ndarray, shape (2, n)
        Measured outputs, zero where missing.
    observed : ndarray of bool, shape (2, n)
        Which output samples were measured.
    want_lags : bool
        Compute the lag rows and their moments (else they are empty).

    Returns
    -------
    yhat : ndarray, shape (2, n)
        Model outputs from rest.
    resid : ndarray, shape (2, n)
        ``y - yhat``, zero where missing.
    lags : ndarray, shape (R, n), R = 5 n_inputs
        Per input ``[w(k-2), w(k-3), w(k-4), v(k-1), v(k-2)]``: what every output sensitivity
        of the model is a combination of (`actuator.identification.refine`).
    gram : ndarray, shape (2, R, R)
        ``sum_k L(k) L(k)'`` over the measured samples of each output.
    lag_resid : ndarray, shape (R, 2)
        ``sum_k L(k) r_j(k)``.
    stats : ndarray, shape (2, 3)
        Per output: measured samples, sum of the residuals, sum of their squares.
    """
    n_in, n = inputs.shape
    rows = 5 * n_in if want_lags else 0
    yhat = np.zeros((2, n))
    lags = np.zeros((rows, n))
    resid = np.empty((2, n))
    c0 = c1 = 0
    s0 = s1 = q0 = q1 = 0.0  # residual sums and squares where measured, taken in the last loop
    for m in range(n_in):
        last = m == n_in - 1  # yhat(k) is complete in the last input's loop
        b00, b01, b10, b11 = b[m, 0, 0], b[m, 0, 1], b[m, 1, 0], b[m, 1, 1]
        v1 = v2 = 0.0  # v(k-1), v(k-2)
        w1 = w2 = w3 = w4 = 0.0  # w(k-1) .. w(k-4)
        row = 5 * m
        for k in range(n):
            if want_lags:
                lags[row, k] = w2
                lags[row + 1, k] = w3
                lags[row + 2, k] = w4
                lags[row + 3, k] = v1
                lags[row + 4, k] = v2
            y0 = yhat[0, k] + b00 * v1 + b01 * v2
            y1 = yhat[1, k] + b10 * v1 + b11 * v2
            yhat[0, k], yhat[1, k] = y0, y1
            if last:
                r0 = r1 = 0.0
                if observed[0, k]:
                    r0 = y[0, k] - y0
                    c0 += 1
                    s0 += r0
                    q0 += r0 * r0
                if observed[1, k]:
                    r1 = y[1, k] - y1
                    c1 += 1
                    s1 += r1
                    q1 += r1 * r1
                resid[0, k], resid[1, k] = r0, r1
            v = inputs[m, k] - a1 * v1 - a2 * v2
            w = v - a1 * w1 - a2 * w2
            v2, v1 = v1, v
            w4, w3, w2, w1 = w3, w2, w1, w
    stats = np.zeros((2, 3))
    stats[0, 0], stats[0, 1], stats[0, 2] = c0, s0, q0
    stats[1, 0], stats[1, 1], stats[1, 2] = c1, s1, q1
    complete = c0 == n and c1 == n
    grams = np.zeros((2, rows, rows))
    lag_resid = np.zeros((rows, 2))
    if want_lags:
        lag_resid = products(lags, resid, np.empty(0))
        if complete:
            g = gram(lags, np.empty(0))
            grams[0], grams[1] = g, g
        else:
            for j in range(2):
                grams[j] = gram(lags, observed[j].astype(np.float64))
    return yhat, resid, lags, grams, lag_resid, stats


@_fast
def score_sums(
    C: Array, lags: Array, resid: Array, weights: Array, span: int
) -> Array:  # pragma: no cover - compiled
    """Moving sums of the per-sample score over ``span + 1`` samples, shape (p, n + span).

    The score of the refinement at sample k is ``g(k) = sum_j w_j r_j(k) C_j L(k)``
    (`actuator.identification.refine._Sensitivity`), and ``h(k) = g(k) + .. + g(k - span)``
    over the full overlap (g zero outside the record): ``h h' / (span + 1)`` is the
    Bartlett-weighted sum of its lagged products (`actuator.identification.refine._newey_west`).

    Parameters
    ----------
    C : ndarray, shape (n_out, p, R)
        Per output, the map from the lag rows to the sensitivities.
    lags : ndarray, shape (R, n)
        The lag rows ``L`` (`model_pass`).
    resid : ndarray, shape (n_out, n)
        Residuals, zero where missing.
    weights : ndarray, shape (n_out,)
        ``1 / s_j^2``.
    span : int
        The lags of the sum.
    """
    n_out, p, rows = C.shape
    n = lags.shape[1]
    g = np.zeros((p, n))
    for j in range(n_out):
        for a in range(p):
            ga = g[a]
            for r in range(rows):
                c = C[j, a, r] * weights[j]
                if c != 0.0:
                    lr, rj = lags[r], resid[j]
                    for k in range(n):
                        ga[k] += c * lr[k] * rj[k]
    h = np.empty((p, n + span))
    head = min(span + 1, n)
    for a in range(p):  # three loops without a branch: filling, full window, draining
        ga, ha = g[a], h[a]
        acc = 0.0
        for k in range(head):
            acc += ga[k]
            ha[k] = acc
        for k in range(head, span + 1):  # a record shorter than the window
            ha[k] = acc
        for k in range(span + 1, n):
            acc += ga[k] - ga[k - span - 1]
            ha[k] = acc
        for k in range(max(n, span + 1), n + span):
            acc -= ga[k - span - 1]
            ha[k] = acc
    return h


@_jit
def sriv_pass(
    u: Array, measured: Array, observed: Mask, a: Array, b: Array, nk: int, padded: Array
) -> Array:  # pragma: no cover - compiled
    """One SRIV iteration's series: fills the workspace and returns the residual variances.

    ``v = u / A`` and the auxiliary-model outputs ``x_j = B_j v``; a missing ``y_j(k)`` is
    replaced by ``x_j(k)`` (`actuator.identification.sriv`); then the prefiltered series
    ``uf = v``, ``xf_j = B_j (v / A)`` and ``yf_j = y_j / A``.

    Parameters
    ----------
    u : ndarray, shape (n,)
        Input.
    measured : ndarray, shape (n_out, n)
        Outputs, zero where missing.
    observed : ndarray of bool, shape (n_out, n)
        Which output samples were measured.
    a : ndarray, shape (na,)
        Denominator after the leading 1.
    b : ndarray, shape (n_out, nb)
        Numerators, first lag ``nk``.
    nk : int
        Input delay [samples].
    padded : ndarray, shape (1 + 2 n_out, pad + n)
        The workspace (`actuator.identification.sriv._Workspace`): written after its ``pad``
        leading zeros, row 0 ``uf``, rows ``1 + 2 j`` ``xf_j``, rows ``2 + 2 j`` ``yf_j``.

    Returns
    -------
    noise_var : ndarray, shape (n_out,)
        Variance of ``y_j - x_j`` over the measured samples.
    """
    if a.size == 2 and b.shape[1] == 2 and nk == 1 and measured.shape[0] == 2:
        return _sriv_pass_2221(u, measured, observed, a[0], a[1], b, padded)
    xs, filled = _sriv_pass_any(u, measured, observed, a, b, nk, padded)
    return residual_var(filled, xs, observed)


@_jit
def residual_var(y: Array, x: Array, observed: Mask) -> Array:  # pragma: no cover - compiled
    """`observed_var` of ``y - x`` without forming it, shape (rows,)."""
    rows, n = y.shape
    out = np.zeros(rows)
    for r in range(rows):
        count = 0
        total = 0.0
        for k in range(n):
            if observed[r, k]:
                count += 1
                total += y[r, k] - x[r, k]
        if count == 0:
            continue
        mean = total / count
        acc = 0.0
        for k in range(n):
            if observed[r, k]:
                dev = y[r, k] - x[r, k] - mean
                acc += dev * dev
        out[r] = acc / count
    return out


@_jit
def _sriv_pass_any(
    u: Array, measured: Array, observed: Mask, a: Array, b: Array, nk: int, padded: Array
) -> tuple[Array, Array]:  # pragma: no cover - compiled
    """`sriv_pass` for any model structure."""
    n_out, n = measured.shape
    na, nb = a.size, b.shape[1]
    pad = padded.shape[1] - n
    v = np.zeros(n)
    w = np.zeros(n)  # v / A
    xs = np.zeros((n_out, n))
    filled = np.empty((n_out, n))
    for k in range(n):
        acc = u[k]
        for lag in range(1, min(na, k) + 1):
            acc -= a[lag - 1] * v[k - lag]
        v[k] = acc
        for lag in range(1, min(na, k) + 1):
            acc -= a[lag - 1] * w[k - lag]
        w[k] = acc
        padded[0, pad + k] = v[k]
        for j in range(n_out):
            x = 0.0
            xf = 0.0
            for lag in range(nb):
                i = k - nk - lag
                if i >= 0:
                    x += b[j, lag] * v[i]
                    xf += b[j, lag] * w[i]
            xs[j, k] = x
            filled[j, k] = measured[j, k] if observed[j, k] else x
            padded[1 + 2 * j, pad + k] = xf
            acc = filled[j, k]
            for lag in range(1, min(na, k) + 1):
                acc -= a[lag - 1] * padded[2 + 2 * j, pad + k - lag]
            padded[2 + 2 * j, pad + k] = acc
    return xs, filled


@_fast
def window_products(
    padded: Array, series: Array, offset: Array, n: int, first: Array, second: Array, weight: Array
) -> Array:  # pragma: no cover - compiled
    """Selected entries of the Gram matrix of a lag matrix, each as one vectorised dot product.

    Row ``r`` of the lag matrix is the window ``padded[series[r], offset[r] : offset[r] + n]``;
    entry ``p`` is ``sum_k weight(k) K[first[p], k] K[second[p], k]``. A BLAS product of the
    whole 12 x n lag matrix computes every entry, and copies the windows first; the IV normal
    equations need 41 of its 78 distinct entries. (The sums may be reassociated, to vectorise.)

    Parameters
    ----------
    padded : ndarray, shape (n_series, pad + n)
        The series, each after its leading zeros.
    series, offset : ndarray of int, shape (rows,)
        Where each row of the lag matrix is.
    n : int
        Samples (columns of the lag matrix).
    first, second : ndarray of int, shape (n_entries,)
        The rows of each entry.
    weight : ndarray, shape (n,) or (0,)
        Per-sample weights (0 leaves an equation out); empty: all 1.
    """
    out = np.zeros(first.size)
    weighted = weight.size > 0
    for start in range(0, n, _BLOCK):  # blocks of samples that stay in the L1 cache
        stop = min(start + _BLOCK, n)
        for p in range(first.size):
            x = padded[series[first[p]], offset[first[p]] + start : offset[first[p]] + stop]
            y = padded[series[second[p]], offset[second[p]] + start : offset[second[p]] + stop]
            acc = 0.0
            if weighted:
                w = weight[start:stop]
                for k in range(stop - start):
                    acc += x[k] * y[k] * w[k]
            else:
                for k in range(stop - start):
                    acc += x[k] * y[k]
            out[p] += acc
    return out


@_jit
def _sriv_pass_2221(
    u: Array, measured: Array, observed: Mask, a1: float, a2: float, b: Array, padded: Array
) -> Array:  # pragma: no cover - compiled
    """`sriv_pass` for the analysis' model (second order, two numerator lags from a delay of
    one sample, two outputs), with every lag in a register and the residual sums taken in the
    same loop: the same arithmetic, several times faster."""
    n = u.size
    pad = padded.shape[1] - n
    b00, b01, b10, b11 = b[0, 0], b[0, 1], b[1, 0], b[1, 1]
    v1 = v2 = w1 = w2 = 0.0  # v = u / A and w = v / A, one and two samples back
    f01 = f02 = f11 = f12 = 0.0  # y_0 / A and y_1 / A, one and two samples back
    c0 = c1 = 0
    s0 = s1 = q0 = q1 = 0.0  # sums and squares of the residuals y_j - x_j where measured
    for k in range(n):
        x0 = b00 * v1 + b01 * v2
        x1 = b10 * v1 + b11 * v2
        padded[1, pad + k] = b00 * w1 + b01 * w2
        padded[3, pad + k] = b10 * w1 + b11 * w2
        v = u[k] - a1 * v1 - a2 * v2
        w = v - a1 * w1 - a2 * w2
        padded[0, pad + k] = v
        y0, y1 = x0, x1
        if observed[0, k]:
            y0 = measured[0, k]
            r = y0 - x0
            c0 += 1
            s0 += r
            q0 += r * r
        if observed[1, k]:
            y1 = measured[1, k]
            r = y1 - x1
            c1 += 1
            s1 += r
            q1 += r * r
        f0 = y0 - a1 * f01 - a2 * f02
        f1 = y1 - a1 * f11 - a2 * f12
        padded[2, pad + k] = f0
        padded[4, pad + k] = f1
        v2, v1, w2, w1 = v1, v, w1, w
        f02, f01, f12, f11 = f01, f0, f11, f1
    out = np.zeros(2)
    if c0:
        out[0] = max(q0 / c0 - (s0 / c0) ** 2, 0.0)
    if c1:
        out[1] = max(q1 / c1 - (s1 / c1) ** 2, 0.0)
    return out


@_jit
def observed_var(x: Array, observed: Mask) -> Array:  # pragma: no cover - compiled
    """Variance of each row over its observed samples (two passes: the mean, then the squares).

    Parameters
    ----------
    x : ndarray, shape (rows, n)
        Series (any unit).
    observed : ndarray of bool, shape (rows, n)
        Which samples count.

    Returns
    -------
    ndarray, shape (rows,)
        Variance [unit^2]; 0 for a row without an observed sample.
    """
    rows, n = x.shape
    out = np.zeros(rows)
    for r in range(rows):
        count = 0
        total = 0.0
        for k in range(n):
            if observed[r, k]:
                count += 1
                total += x[r, k]
        if count == 0:
            continue
        mean = total / count
        acc = 0.0
        for k in range(n):
            if observed[r, k]:
                dev = x[r, k] - mean
                acc += dev * dev
        out[r] = acc / count
    return out


@_jit
def _zoh_values(
    q: NDArray[np.complex128], dt: float, gain: float, tau: complex, has_tau: bool
) -> tuple[bool, NDArray[np.complex128]]:  # pragma: no cover - compiled
    """`actuator.identification.zoh_map.theta` at ``q`` (complex for a complex step), by the
    closed-form ZOH of the two-state model (Putzer's formula).

    Returns ``(ok, coefficients)``; not ok near repeated poles, where the caller takes the
    general matrix exponential. Complex poles are handled in real form (exp, cos, sin of their
    real and imaginary parts), so that at a real ``q`` every result is exactly real: a complex
    step reads any rounding left in an imaginary part as a derivative.
    """
    out = np.zeros(10 if has_tau else 6, dtype=np.complex128)
    R, L, Ke, beta, gamma = q[0], q[1], q[2], q[3], q[4]
    a00, a01, a10, a11 = -R / L, -Ke / L, gamma, -beta
    tr = a00 + a11
    det = a00 * a11 - a01 * a10
    # (l1 - l2)^2 = tr^2 - 4 det, in the form without the cancellation of two large squares
    disc = (a00 - a11) * (a00 - a11) + 4.0 * a01 * a10
    root = cmath.sqrt(disc)
    l1, l2 = (tr + root) / 2.0, (tr - root) / 2.0
    gap = l1 - l2
    # Near repeated poles the closed form divides differences of nearly equal exponentials by the
    # gap: its values keep their digits down to a gap of 1e-6 of the poles, but the complex-step
    # derivatives lose about eps (scale / gap)^3, 1 % at 1e-5. From 1e-3 down the caller takes
    # the general matrix exponential, whose derivatives are right to 1e-9 there.
    if abs(gap) < 1e-3 * max(abs(l1), abs(l2), 1.0 / dt) or abs(l1) * dt < 1e-9 or abs(l2) * dt < 1e-9:
        return False, out
    if disc.real < 0.0:
        w = cmath.sqrt(-disc) / 2.0
        s = tr / 2.0
        growth = cmath.exp(s * dt)
        sinc = cmath.sin(w * dt) / w  # sin(w dt) / w [s]
        c1 = growth * sinc
        c0 = growth * (cmath.cos(w * dt) - s * sinc)
        # int_0^dt exp(A t) dt = A^-1 (exp(A dt) - I), A^-1 = (tr I - A) / det (Cayley-Hamilton)
        d1 = (1.0 - c0) / det
        d0 = c1 - d1 * tr
    else:
        e1, e2 = cmath.exp(l1 * dt), cmath.exp(l2 * dt)
        f1, f2 = (e1 - 1.0) / l1, (e2 - 1.0) / l2  # integrals of exp(l s) over one period
        c0, c1 = (l1 * e2 - l2 * e1) / gap, (e1 - e2) / gap
        d0, d1 = (l1 * f2 - l2 * f1) / gap, (f1 - f2) / gap
    m00, m01, m10, m11 = d0 + d1 * a00, d1 * a01, d1 * a10, d0 + d1 * a11
    Ad00, Ad01, Ad10, Ad11 = c0 + c1 * a00, c1 * a01, c1 * a10, c0 + c1 * a11
    g = gain / L
    out[0] = -(Ad00 + Ad11)
    out[1] = Ad00 * Ad11 - Ad01 * Ad10
    # Numerators C_j adj(zI - Ad) b for each input column b, outputs I = x1 and w = x2.
    for m in range(2 if has_tau else 1):
        b0, b1 = (m00 * g, m10 * g) if m == 0 else (-m01 * tau, -m11 * tau)
        out[2 + 4 * m] = b0
        out[3 + 4 * m] = -Ad11 * b0 + Ad01 * b1
        out[4 + 4 * m] = b1
        out[5 + 4 * m] = Ad10 * b0 - Ad00 * b1
    return True, out


@_jit
def zoh_theta(
    q: Array, dt: float, gain: float, tau: float, has_tau: bool
) -> tuple[bool, Array]:  # pragma: no cover - compiled
    """The discrete coefficients at a real ``q`` (`_zoh_values`), ``(ok, theta)``."""
    ok, values = _zoh_values(q.astype(np.complex128), dt, gain, complex(tau), has_tau)
    return ok, values.real.copy()


@_jit
def zoh_jacobian(
    q: Array, dt: float, gain: float, free: NDArray[np.intp], tau: float, has_tau: bool
) -> tuple[bool, Array]:  # pragma: no cover - compiled
    """``d theta / d (log q_free, tau)`` by complex steps of 1e-20 (`_zoh_values`), ``(ok, T)``."""
    h = 1e-20
    step = cmath.exp(1j * h)
    n_free = free.size
    T = np.zeros((10 if has_tau else 6, n_free + (1 if has_tau else 0)))
    base = q.astype(np.complex128)
    for c in range(n_free):
        qc = base.copy()
        qc[free[c]] *= step
        ok, values = _zoh_values(qc, dt, gain, complex(tau), has_tau)
        if not ok:
            return False, T
        T[:, c] = values.imag / h
    if has_tau:
        ok, values = _zoh_values(base, dt, gain, complex(tau, h), has_tau)
        if not ok:
            return False, T
        T[:, n_free] = values.imag / h
    return True, T


@_jit
def signal_summary(x: Array) -> Array:  # pragma: no cover - compiled
    """What the acceptance rules ask of a raw signal, in one pass (and one for the variance).

    Returns ``[nan, inf, run, run_start, finite, min, max, at_min, at_max, mean, var]``: the
    counts of NaN and infinite samples, the longest run of NaN and where it starts, and over the
    finite samples their count, extremes, how many sit at each extreme, mean and (population)
    variance. The statistics of an empty set are NaN.
    """
    n = x.size
    nan = inf = finite = 0
    run = best = best_start = start = 0
    lo, hi = np.inf, -np.inf
    total = 0.0
    for k in range(n):
        v = x[k]
        if np.isnan(v):
            nan += 1
            if run == 0:
                start = k
            run += 1
            if run > best:
                best, best_start = run, start
            continue
        run = 0
        if np.isinf(v):
            inf += 1
            continue
        finite += 1
        total += v
        lo = min(lo, v)
        hi = max(hi, v)
    mean = total / finite if finite else np.nan
    at_lo = at_hi = 0
    acc = 0.0
    for k in range(n):
        v = x[k]
        if np.isfinite(v):
            at_lo += v == lo
            at_hi += v == hi
            acc += (v - mean) * (v - mean)
    var = acc / finite if finite else np.nan
    if not finite:
        lo = hi = np.nan
    out = np.empty(11)
    out[0], out[1], out[2], out[3], out[4] = nan, inf, best, best_start, finite
    out[5], out[6], out[7], out[8], out[9], out[10] = lo, hi, at_lo, at_hi, mean, var
    return out


@_jit
def normal_equations(
    theta: Array,
    T: Array,
    flat: NDArray[np.intp],
    source: NDArray[np.intp],
    gram: Array,
    lag_resid: Array,
    weights: Array,
) -> tuple[Array, Array, Array]:  # pragma: no cover - compiled
    """The Gauss-Newton normal equations of the refinement from the moments of one pass.

    The sensitivities of output j in the coordinates of ``T`` are ``C_j L`` with
    ``C_j = T' M_j``, ``M_j`` the sparse map from the lag rows to ``d yhat_j / d theta``
    (entries ``flat``, values ``[-theta, 1][source]``, `actuator.identification.refine._chain`).

    Returns ``C`` (2, p, R), the information ``sum_j w_j C_j gram_j C_j'`` (p, p) and the
    gradient ``sum_j w_j C_j lag_resid[:, j]`` (p,).
    """
    n_theta, p = T.shape
    rows = gram.shape[1]
    M = np.zeros(2 * n_theta * rows)
    for e in range(flat.size):
        M[flat[e]] = -theta[source[e]] if source[e] < n_theta else 1.0
    M = M.reshape((2, n_theta, rows))
    C = np.zeros((2, p, rows))
    info = np.zeros((p, p))
    grad = np.zeros(p)
    for j in range(2):  # small loops: they compile in a fraction of the time of matmul
        for a in range(p):
            for r in range(rows):
                acc = 0.0
                for t in range(n_theta):
                    acc += T[t, a] * M[j, t, r]
                C[j, a, r] = acc
        CG = np.zeros((p, rows))
        for a in range(p):
            for r in range(rows):
                acc = 0.0
                for s in range(rows):
                    acc += C[j, a, s] * gram[j, s, r]
                CG[a, r] = acc
            acc = 0.0
            for r in range(rows):
                acc += C[j, a, r] * lag_resid[r, j]
            grad[a] += weights[j] * acc
        for a in range(p):
            for c in range(p):
                acc = 0.0
                for r in range(rows):
                    acc += CG[a, r] * C[j, c, r]
                info[a, c] += weights[j] * acc
    return C, info, grad


@_jit
def iv_blocks(
    products: Array,
    needed: NDArray[np.intp],
    entry: NDArray[np.intp],
    size: int,
    gather: NDArray[np.intp],
    gather_sign: Array,
    weights: Array,
) -> Array:  # pragma: no cover - compiled
    """The weighted IV normal equations' blocks from the Gram entries (`window_products`).

    ``G[needed] = products[entry]`` (the rest zero, and ``G[size] = 0`` for the entries a block
    does not fill), then ``sum_j weights[j] G[gather[j]] gather_sign[j]``: the flat layout
    ``[lhs (p x p), information (p x p), rhs (p)]`` of `actuator.identification.sriv._Layout`.
    """
    G = np.zeros(size + 1)
    for e in range(needed.size):
        G[needed[e]] = products[entry[e]]
    n_out, width = gather.shape
    out = np.zeros(width)
    for j in range(n_out):
        for c in range(width):
            out[c] += weights[j] * G[gather[j, c]] * gather_sign[j, c]
    return out

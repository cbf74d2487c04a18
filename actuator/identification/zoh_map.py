"""The ZOH map from the identifiable set to the discrete coefficients, and its Jacobian.

``q = [R, L, Ke, D/J, Kt/J]`` (and a friction-torque gain ``tau = Tc / J``) gives the discrete
transfer functions of the two-state model sampled through a zero-order hold; the refinement
(`actuator.identification.refine`) chains its Jacobian with the output sensitivities. The map is
evaluated on Python scalars: for a 2x2 matrix numpy's per-call overhead is most of the cost, and
the closed form is analytic, so complex-step derivatives pass through it.
"""

from __future__ import annotations

import cmath
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from actuator.model.statespace import identifiable_ss, zoh

__all__ = ["theta", "theta_jacobian"]

Array = NDArray[np.float64]
Num = float | complex


def _zoh2(a00: Num, a01: Num, a10: Num, a11: Num, dt: float) -> tuple[complex, ...] | None:
    """Scalars of the closed-form ZOH of a 2-state system (Putzer's formula), or None near
    repeated poles.

    ``exp(A t) = c0 I + c1 A`` with scalar functions of the two eigenvalues, and the integral of
    it over one period ``d0 I + d1 A``. Returns ``(c0, c1, d0, d1)``. Python scalars, not numpy:
    for a 2x2 matrix the call overhead of numpy is most of the cost, and complex-step
    derivatives pass through these analytic formulas. Complex poles are handled in real form
    (exp, cos, sin of their real and imaginary parts), so that at a real A every result is
    exactly real: a complex step reads any rounding left in an imaginary part as a derivative.

    Parameters
    ----------
    a00, a01, a10, a11 : float or complex
        Entries of the state matrix A [1/s and mixed units].
    dt : float
        Sample period [s].
    """
    tr = a00 + a11
    det = a00 * a11 - a01 * a10
    # (l1 - l2)^2 = tr^2 - 4 det, in the form without the cancellation of two large squares
    disc = (a00 - a11) * (a00 - a11) + 4.0 * a01 * a10
    root = cmath.sqrt(disc)
    l1, l2 = (tr + root) / 2.0, (tr - root) / 2.0
    gap = l1 - l2
    if abs(gap) < 1e-6 * max(abs(l1), abs(l2), 1.0 / dt) or abs(l1) * dt < 1e-9 or abs(l2) * dt < 1e-9:
        return None
    if disc.real < 0.0:
        # Complex poles s +- i w of a real A: the real form. The complex form would leave
        # rounding in the imaginary parts (1e-17 relative), which a complex step of 1e-20 reads
        # as a derivative; here every quantity is exactly real at a real A.
        w = cmath.sqrt(-disc) / 2.0
        s = tr / 2.0
        growth = cmath.exp(s * dt)
        sinc = cmath.sin(w * dt) / w  # sin(w dt) / w [s]
        c1 = growth * sinc
        c0 = growth * (cmath.cos(w * dt) - s * sinc)
        # int_0^dt exp(A t) dt = A^-1 (exp(A dt) - I), A^-1 = (tr I - A) / det (Cayley-Hamilton)
        d1 = (1.0 - c0) / det
        return c0, c1, c1 - d1 * tr, d1
    e1, e2 = cmath.exp(l1 * dt), cmath.exp(l2 * dt)
    f1, f2 = (e1 - 1.0) / l1, (e2 - 1.0) / l2  # integrals of exp(l s) over one period
    return (l1 * e2 - l2 * e1) / gap, (e1 - e2) / gap, (l1 * f2 - l2 * f1) / gap, (f1 - f2) / gap


def _theta_values(q: Sequence[Num], dt: float, amplifier_gain: float, tau: Num | None) -> list[Num]:
    """`theta` as a list of Python scalars (complex when ``q`` or ``tau`` is)."""
    R, L, Ke, beta, gamma = q
    a00, a01, a10, a11 = -R / L, -Ke / L, gamma, -beta
    fast = _zoh2(a00, a01, a10, a11, dt)
    if fast is None:  # near repeated poles: the general matrix exponential
        return list(_theta_general(np.asarray(q), dt, amplifier_gain, tau))
    c0, c1, d0, d1 = fast
    m00, m01, m10, m11 = d0 + d1 * a00, d1 * a01, d1 * a10, d0 + d1 * a11
    Ad00, Ad01, Ad10, Ad11 = c0 + c1 * a00, c1 * a01, c1 * a10, c0 + c1 * a11
    g = amplifier_gain / L
    cols = [(m00 * g, m10 * g)]
    if tau is not None:
        cols.append((-m01 * tau, -m11 * tau))
    real = not any(isinstance(x, complex) for x in (*q, tau))
    if real:  # the eigenvalues were complex numbers; the exponential is real
        Ad00, Ad01, Ad10, Ad11 = Ad00.real, Ad01.real, Ad10.real, Ad11.real
        cols = [(b0.real, b1.real) for b0, b1 in cols]
    out: list[Num] = [-(Ad00 + Ad11), Ad00 * Ad11 - Ad01 * Ad10]
    # Numerators C_j adj(zI - Ad) b for each input column b, outputs I = x1 and w = x2.
    for b0, b1 in cols:
        out += [b0, -Ad11 * b0 + Ad01 * b1, b1, Ad10 * b0 - Ad00 * b1]
    return out


def _theta_general(q: Array, dt: float, amplifier_gain: float, tau: Num | None) -> Array:
    """`theta` through the general matrix exponential (for near-repeated poles)."""
    A, B = identifiable_ss(q, amplifier_gain)
    if tau is not None:
        B = np.hstack([B, np.array([[0.0 * tau], [-tau]])])
    Ad, Bd = zoh(A, B, dt)
    a = np.array([-np.trace(Ad), np.linalg.det(Ad)])
    parts = [a]
    for m in range(Bd.shape[1]):
        b = Bd[:, m]
        parts.append(
            np.array([b[0], -Ad[1, 1] * b[0] + Ad[0, 1] * b[1], b[1], Ad[1, 0] * b[0] - Ad[0, 0] * b[1]])
        )
    return np.concatenate(parts)


def theta(q: Array, dt: float, amplifier_gain: float, tau: complex | float | None = None) -> Array:
    """Discrete coefficients ``[a1, a2, (b_i1, b_i2, b_w1, b_w2) per input]``.

    The inputs are the voltage and, when ``tau`` is given, a friction-torque input of unit shape
    (the sign of the speed) scaled by ``tau = Tc / J`` [rad/s^2].

    Parameters
    ----------
    q : ndarray, shape (5,)
        ``[R, L, Ke, D/J, Kt/J]`` [ohm, H, V s/rad, 1/s, N m/(A kg m^2)]; complex for a complex step.
    dt : float
        Sample period [s].
    amplifier_gain : float
        Ag [V/V].
    tau : float or complex, optional
        ``Tc / J`` [rad/s^2]; None: the voltage input only (6 coefficients, else 10).

    Returns
    -------
    ndarray
        The coefficients: ``a`` dimensionless; ``b`` of current [A/V] and speed [rad/(s V)] for
        the voltage, [A] and [rad/s] for the friction input (its unit shape, ``tau`` included).
    """
    values = _theta_values(np.asarray(q).tolist(), dt, amplifier_gain, tau)
    return np.array(values)


def theta_jacobian(
    q: Array, dt: float, amplifier_gain: float, free: Array, tau: float | None = None
) -> Array:
    """``d theta / d (log q_free, tau)``, shape (len(theta), n_free [+ 1]).

    Complex-step differentiation: the ZOH map is analytic, so ``Im theta(q e^{ih}) / h`` is the
    derivative to machine precision with one evaluation per coordinate and no cancellation,
    provided that the evaluation is exactly real at a real ``q`` (`_zoh2` keeps complex poles in
    real form for that).

    Parameters
    ----------
    q, dt, amplifier_gain, tau
        As in `theta` (real).
    free : ndarray of bool, shape (5,)
        The coordinates of ``q`` to differentiate by (in log q).
    """
    h = 1e-20
    base = [complex(x) for x in np.asarray(q).tolist()]
    step = cmath.exp(1j * h)
    cols = []
    for k in np.flatnonzero(free).tolist():
        qc = base.copy()
        qc[k] *= step
        cols.append([v.imag / h for v in _theta_values(qc, dt, amplifier_gain, tau)])
    if tau is not None:
        cols.append([v.imag / h for v in _theta_values(base, dt, amplifier_gain, tau + 1j * h)])
    return np.array(cols).T

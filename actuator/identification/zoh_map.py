"""The ZOH map from the identifiable set to the discrete coefficients, and its Jacobian.

``q = [R, L, Ke, D/J, Kt/J]`` (and a friction-torque gain ``tau = Tc / J``) gives the discrete
transfer functions of the two-state model sampled through a zero-order hold; the refinement
(`actuator.identification.refine`) chains its Jacobian with the output sensitivities. The map is
the closed-form ZOH of a 2x2 system (Putzer's formula), compiled on scalars
(`actuator.identification.kernels.zoh_theta`): for a 2x2 matrix numpy's per-call overhead would
be most of the cost, and the closed form is analytic, so complex-step derivatives pass through
it. Near repeated poles, where the closed form loses its digits, the general matrix exponential
is used instead.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from actuator.identification.kernels import zoh_jacobian, zoh_theta
from actuator.model.statespace import identifiable_ss, zoh

__all__ = ["theta", "theta_jacobian"]

Array = NDArray[np.float64]
Num = float | complex


def _theta_general(q: Array, dt: float, amplifier_gain: float, tau: Num | None) -> Array:
    """`theta` through the general matrix exponential (for near-repeated poles); complex for a
    complex step."""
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


def theta(q: Array, dt: float, amplifier_gain: float, tau: float | None = None) -> Array:
    """Discrete coefficients ``[a1, a2, (b_i1, b_i2, b_w1, b_w2) per input]``.

    The inputs are the voltage and, when ``tau`` is given, a friction-torque input of unit shape
    (the sign of the speed) scaled by ``tau = Tc / J`` [rad/s^2].

    Parameters
    ----------
    q : ndarray, shape (5,)
        ``[R, L, Ke, D/J, Kt/J]`` [ohm, H, V s/rad, 1/s, N m/(A kg m^2)].
    dt : float
        Sample period [s].
    amplifier_gain : float
        Ag [V/V].
    tau : float, optional
        ``Tc / J`` [rad/s^2]; None: the voltage input only (6 coefficients, else 10).

    Returns
    -------
    ndarray
        The coefficients: ``a`` dimensionless; ``b`` of current [A/V] and speed [rad/(s V)] for
        the voltage, [A] and [rad/s] for the friction input (its unit shape, ``tau`` included).
    """
    ok, values = zoh_theta(np.asarray(q, dtype=float), dt, amplifier_gain, float(tau or 0.0), tau is not None)
    if ok:
        return values
    return _theta_general(np.asarray(q, dtype=float), dt, amplifier_gain, tau)


def theta_jacobian(
    q: Array, dt: float, amplifier_gain: float, free: Array, tau: float | None = None
) -> Array:
    """``d theta / d (log q_free, tau)``, shape (len(theta), n_free [+ 1]).

    Complex-step differentiation: the ZOH map is analytic, so ``Im theta(q e^{ih}) / h`` is the
    derivative to machine precision with one evaluation per coordinate and no cancellation,
    provided that the evaluation is exactly real at a real ``q`` (`kernels.zoh_theta` keeps
    complex poles in real form for that).

    Parameters
    ----------
    q, dt, amplifier_gain, tau
        As in `theta` (real).
    free : ndarray of bool, shape (5,)
        The coordinates of ``q`` to differentiate by (in log q).
    """
    ok, T = zoh_jacobian(
        np.asarray(q, dtype=float),
        dt,
        amplifier_gain,
        np.flatnonzero(free),
        float(tau or 0.0),
        tau is not None,
    )
    if ok:
        return T
    # Near repeated poles: complex steps through the general matrix exponential.
    h = 1e-20
    base = np.asarray(q, dtype=complex)
    cols = []
    for k in np.flatnonzero(free).tolist():
        qc = base.copy()
        qc[k] *= np.exp(1j * h)
        cols.append(_theta_general(qc, dt, amplifier_gain, tau).imag / h)
    if tau is not None:
        cols.append(_theta_general(base, dt, amplifier_gain, tau + 1j * h).imag / h)
    return np.array(cols).T

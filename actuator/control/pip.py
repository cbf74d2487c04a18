"""Proportional-Integral-Plus (PIP) position control designed from the common model (paper, 4.2).

The design model is the paper's eq. (3): speed and position sampled at ``dt``, driven by the
current demand through an ideal current loop (the current applied to the motor is the one
demanded, held over the sample)::

    [w(k+1)]   [a11  0] [w(k)]   [b1]
    [x(k+1)] = [a21  1] [x(k)] + [b2] I(k)

from the exact ZOH of ``dw/dt = (Kt I - D w) / J``, ``dx/dt = lead / (2 pi N) w``. It is augmented
with the integral-of-position-error state ``z(k) = z(k-1) + x_d(k) - x(k)`` (the non-minimal state
``s = [w, x, z]``, all measured or computed), and the state-variable feedback

    I(k) = -k_w w(k) - k_x x(k) + k_i z(k)

places the three closed-loop poles: two from a natural frequency and damping ratio, the third on
the real axis ``third_pole_factor`` times faster, all mapped from s to z by ``z = exp(s dt)``.

The law runs in incremental form, ``I(k) = I(k-1) - k_w dw(k) - k_x dx(k) + k_i (x_d(k) - x(k))``,
with the demand clamped to the current limit and the *clamped* value stored: while the demand
saturates the integral stops accumulating, so saturation causes no wind-up. Unsaturated, the
incremental and positional laws give the same demand.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from actuator.model.params import REFERENCE_CONSTANTS, REFERENCE_LIMITS, Constants, PhysicalParams
from actuator.model.statespace import zoh

__all__ = [
    "PipController",
    "PipDesign",
    "augmented_model",
    "design_pip",
    "desired_poles",
    "place_poles",
    "speed_position_model",
    "step_metrics",
]

Array = NDArray[np.float64]


def speed_position_model(p: PhysicalParams, c: Constants, dt: float) -> tuple[Array, Array]:
    """The paper's eq. (3): exact ZOH of the speed-position model with the current as input.

    Parameters
    ----------
    p : PhysicalParams
        Physical parameters (only D, J and Kt enter) [SI].
    c : Constants
        Gear ratio and screw lead (the known row of the model).
    dt : float
        Sample period [s].

    Returns
    -------
    A : ndarray, shape (2, 2)
        ``[[a11, 0], [a21, 1]]``; states speed [rad/s] and position [m].
    B : ndarray, shape (2,)
        ``[b1, b2]`` [rad/s per A, m per A].
    """
    Ac = np.array([[-p.D / p.J, 0.0], [c.position_per_rad, 0.0]])
    Bc = np.array([[p.Kt / p.J], [0.0]])
    Ad, Bd = zoh(Ac, Bc, dt)
    Ad[0, 1] = 0.0  # exactly: position does not act on speed
    Ad[1, 1] = 1.0
    return Ad, Bd[:, 0].copy()


def augmented_model(A: Array, B: Array) -> tuple[Array, Array, Array]:
    """Non-minimal state space of the PIP design, ``s = [w, x, z]``.

    ``s(k+1) = F s(k) + g I(k) + h x_d(k+1)`` with ``z(k+1) = z(k) + x_d(k+1) - x(k+1)``.

    Returns
    -------
    F : ndarray, shape (3, 3)
    g : ndarray, shape (3,)
    h : ndarray, shape (3,)
        ``[0, 0, 1]``: the demand enters through the integrator.
    """
    F = np.zeros((3, 3))
    F[:2, :2] = A
    F[2, :2] = -A[1, :]
    F[2, 2] = 1.0
    g = np.array([B[0], B[1], -B[1]])
    return F, g, np.array([0.0, 0.0, 1.0])


def desired_poles(
    wn_hz: float, zeta: float, dt: float, third_pole_factor: float = 10.0
) -> NDArray[np.complex128]:
    """Closed-loop poles in z: ``exp(s dt)`` of ``s = -zeta wn +/- j wn sqrt(1 - zeta^2)`` and ``-f wn``.

    Parameters
    ----------
    wn_hz : float
        Natural frequency of the dominant pair [Hz].
    zeta : float
        Damping ratio of the dominant pair, ``0 < zeta``; ``zeta >= 1`` gives two real poles.
    dt : float
        Sample period [s].
    third_pole_factor : float
        The third (real) pole is this many times faster than ``wn``.
    """
    if not (wn_hz > 0 and zeta > 0 and dt > 0 and third_pole_factor > 0):
        raise ValueError("wn_hz, zeta, dt and third_pole_factor must be positive")
    wn = 2.0 * math.pi * wn_hz
    root = cmath.sqrt(complex(zeta * zeta - 1.0))
    s = [-zeta * wn + wn * root, -zeta * wn - wn * root, -third_pole_factor * wn]
    return np.exp(np.array(s, dtype=complex) * dt)


def place_poles(F: Array, g: Array, poles: NDArray[np.complex128]) -> Array:
    """Single-input pole placement by Ackermann's formula.

    Returns ``K`` such that ``eig(F - g K) = poles`` (poles closed under conjugation).

    Raises
    ------
    ValueError
        If ``(F, g)`` is not controllable.
    """
    n = F.shape[0]
    ctrb = np.column_stack([np.linalg.matrix_power(F, j) @ g for j in range(n)])
    if np.linalg.cond(ctrb) > 1e14:
        raise ValueError("the design model is not controllable from the current demand")
    coeffs = np.real(np.poly(poles))  # monic characteristic polynomial, highest power first
    phi = sum(c * np.linalg.matrix_power(F, n - j) for j, c in enumerate(coeffs))
    last = np.zeros(n)
    last[-1] = 1.0
    return np.asarray(np.linalg.solve(ctrb.T, last) @ phi, dtype=float)


def step_metrics(t: Array, y: Array, final: float, band: float = 0.02) -> tuple[float, float]:
    """Percent overshoot and settling time of a step response.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Time from the step [s].
    y : ndarray, shape (n,)
        Response, starting from 0 [any unit].
    final : float
        Final value of the step (non-zero).
    band : float
        Settling band as a fraction of ``final`` (0.02: the 2 % settling time).

    Returns
    -------
    overshoot_percent : float
        ``100 (max(y/final) - 1)``, 0 when the response never exceeds the final value.
    settling_s : float
        Time of the first sample after which ``y`` stays within the band; ``nan`` if it never
        settles within the record.
    """
    r = np.asarray(y, dtype=float) / final
    overshoot = max(0.0, 100.0 * (float(r.max()) - 1.0))
    outside = np.flatnonzero(np.abs(r - 1.0) > band)
    if outside.size == 0:
        return overshoot, float(t[0])
    last = int(outside[-1])
    if last == r.size - 1:
        return overshoot, math.nan
    return overshoot, float(t[last + 1])


@dataclass(frozen=True)
class PipDesign:
    """PIP gains designed by pole placement, with what the design predicts.

    Attributes
    ----------
    dt : float
        Sample period [s].
    wn_hz, zeta, third_pole_factor : float
        The specification.
    A, B : ndarray
        Eq. (3) design model.
    k_w : float
        Speed gain [A per rad/s].
    k_x : float
        Position gain [A/m].
    k_i : float
        Integral gain [A/m per sample].
    poles : ndarray of complex
        Requested closed-loop poles in z.
    current_limit_a : float
        The demand is clamped to +/- this [A].
    overshoot_percent, settling_s : float
        Predicted by the design model (linear, ideal current loop, 2 % band).
    """

    dt: float
    wn_hz: float
    zeta: float
    third_pole_factor: float
    A: Array = field(repr=False)
    B: Array = field(repr=False)
    k_w: float
    k_x: float
    k_i: float
    poles: NDArray[np.complex128] = field(repr=False)
    current_limit_a: float
    overshoot_percent: float
    settling_s: float

    @property
    def gains(self) -> Array:
        """State feedback ``K`` on ``s = [w, x, z]``: ``I = -K s``, so ``K = [k_w, k_x, -k_i]``."""
        return np.array([self.k_w, self.k_x, -self.k_i])

    def closed_loop(self) -> Array:
        """Closed-loop matrix ``F - g K`` of the design model."""
        F, g, _ = augmented_model(self.A, self.B)
        return F - np.outer(g, self.gains)

    def closed_loop_poles(self) -> NDArray[np.complex128]:
        """Eigenvalues of `closed_loop` (z plane), sorted by angle then magnitude."""
        eig = np.linalg.eigvals(self.closed_loop()).astype(complex)
        return np.asarray(eig[np.lexsort((np.abs(eig), np.angle(eig)))], dtype=complex)

    def step_response(self, duration_s: float) -> tuple[Array, Array]:
        """Design-model position response to a unit step of the demand at ``t = 0``.

        Returns ``(t, x)``: time [s] and position per unit demand, ``x(0) = 0``.
        """
        Acl = self.closed_loop()
        n = max(2, round(duration_s / self.dt) + 1)
        s = np.array([0.0, 0.0, 1.0])  # z(0) = x_d(0) - x(0) = 1
        x = np.empty(n)
        h = np.array([0.0, 0.0, 1.0])
        for k in range(n):
            x[k] = s[1]
            s = Acl @ s + h
        return np.arange(n, dtype=float) * self.dt, x


def design_pip(
    params: PhysicalParams,
    *,
    dt: float = 1e-3,
    wn_hz: float = 2.0,
    zeta: float = 0.5,
    third_pole_factor: float = 10.0,
    constants: Constants = REFERENCE_CONSTANTS,
    current_limit_a: float = REFERENCE_LIMITS.current_limit_a,
) -> PipDesign:
    """Design PIP gains from physical parameters by pole placement.

    Parameters
    ----------
    params : PhysicalParams
        Design model [SI] (nominal, or the latest condition-monitoring estimate).
    dt : float
        Sample period [s].
    wn_hz : float
        Natural frequency of the dominant closed-loop pair [Hz] (default 2).
    zeta : float
        Its damping ratio (default 0.5: 16.3 % overshoot for a pure second-order response).
    third_pole_factor : float
        The third pole at ``s = -third_pole_factor * wn`` (default 10).
    constants : Constants
        Gear ratio and screw lead.
    current_limit_a : float
        Limit of the current demand [A].

    Returns
    -------
    PipDesign

    Examples
    --------
    >>> from actuator.model.params import REFERENCE
    >>> d = design_pip(REFERENCE)
    >>> bool(abs(d.overshoot_percent - 16.3) < 2.0)
    True
    """
    if not current_limit_a > 0:
        raise ValueError(f"current_limit_a must be positive, got {current_limit_a}")
    A, B = speed_position_model(params, constants, dt)
    F, g, _ = augmented_model(A, B)
    poles = desired_poles(wn_hz, zeta, dt, third_pole_factor)
    K = place_poles(F, g, poles)
    k_w, k_x, k_i = float(K[0]), float(K[1]), -float(K[2])
    partial = PipDesign(
        dt, wn_hz, zeta, third_pole_factor, A, B, k_w, k_x, k_i, poles, current_limit_a, 0.0, 0.0
    )
    # Long enough to settle: ten envelope time constants of the slowest pole.
    slowest = min(-np.log(np.abs(poles)) / dt)
    t, x = partial.step_response(10.0 / slowest)
    overshoot, settling = step_metrics(t, x, 1.0)
    return PipDesign(
        dt, wn_hz, zeta, third_pole_factor, A, B, k_w, k_x, k_i, poles, current_limit_a, overshoot, settling
    )


class PipController:
    """The incremental PIP law with the demand clamped to the current limit (no wind-up).

    Parameters
    ----------
    design : PipDesign
        Gains and current limit.

    Notes
    -----
    Time enters only through the sample index: the caller steps the law once per sample of
    ``design.dt`` (simulated or wall-clock; the law never reads a clock). Changing the design
    with `retune` is bumpless: the stored demand carries over and only the increments change.
    """

    def __init__(self, design: PipDesign) -> None:
        self.design = design
        self._kw, self._kx, self._ki = design.k_w, design.k_x, design.k_i
        self._limit = design.current_limit_a
        self.reset()

    def reset(self, demand: float = 0.0) -> None:
        """Forget the past: the next step starts from ``demand`` [A] with no increment history."""
        self.demand = float(demand)
        self._w_prev: float | None = None
        self._x_prev = 0.0

    def retune(self, design: PipDesign) -> None:
        """Switch to new gains without a bump in the demand."""
        self.design = design
        self._kw, self._kx, self._ki = design.k_w, design.k_x, design.k_i
        self._limit = design.current_limit_a

    def step(self, w: float, x: float, x_demand: float) -> float:
        """One sample of the law: speed [rad/s], position [m], demand [m] -> current demand [A]."""
        if self._w_prev is None:  # first sample: no increment of w or x yet
            self._w_prev, self._x_prev = w, x
        u = (
            self.demand
            - self._kw * (w - self._w_prev)
            - self._kx * (x - self._x_prev)
            + self._ki * (x_demand - x)
        )
        limit = self._limit
        u = limit if u > limit else (-limit if u < -limit else u)
        self.demand = u  # the applied (clamped) demand: what the next increment builds on
        self._w_prev, self._x_prev = w, x
        return u

"""The control model of the closed-loop identification (paper, section 4.1): the load at the
screw, driven by the demand, and its exact discrete form.

The model is the mechanical part of the actuator at the load, the current (or force) loop
assumed fast, as in the paper::

    M x'' + Fv x' + Fc sign(x') + offset = force_per_unit * u

with ``u`` the demand signal (current demand [A] for the EMA, the drive's voltage [V] for a rig
with a force drive), ``force_per_unit`` known [N per unit of u], ``x`` the measured position [m].
Only the demand and the position are needed: no current or speed channel.

Discrete model
--------------
Divided by M, with ``alpha = Fv / M`` [1/s], ``beta = force_per_unit / M``, ``gamma = Fc / M``,
``delta = offset / M`` [m/s^2 per unit]: the acceleration input ``f = beta u - gamma s - delta``
(``s`` the sign of the velocity, see below) drives the velocity through ``1 / (s + alpha)`` and the position
through one more integrator. Held over each sample (the demand is piecewise constant), the exact
discrete model from ``f`` to the position is, with ``a = exp(-alpha T)``, ``k1 = (1 - a) / alpha``
and ``k2 = (T - k1) / alpha``::

    x(k) = x0 + v0 phi(k) + [k2 q^-1 + (k1^2 - a k2) q^-2] / ((1 - q^-1)(1 - a q^-1)) f(k)

with ``phi`` the response to the initial velocity ``v0``. The integrator is known (the paper's
``a21, a22, b2`` row); the one pole ``a`` and the three input gains are estimated, with ``x0`` and
``v0`` as nuisance parameters. Given ``alpha`` and the sign pattern the model is linear in
``(beta, gamma, delta, x0, v0)``, so those are solved exactly at every step (variable projection)
and only ``alpha`` is iterated.

The EMA mapping
---------------
For the EMA (motor, gearbox N, screw lead l), the position is ``x = l / (2 pi N) theta`` with
``theta`` the motor angle, so ``omega = r v`` with ``r = 2 pi N / l`` [rad/m]. The motor equation
``J omega' = Kt I - D omega - Tc sign(omega)`` times ``r`` is::

    J r^2 x'' + D r^2 x' + Tc r sign(x') = Kt r I

so ``mass = J r^2``, ``Fv = D r^2``, ``Fc = Tc r`` and ``force_per_unit = Kt r`` per ampere of
current demand (`ema_load_parameters`).

The estimator is `actuator.identification.closed_loop.identify_loop`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

__all__ = ["LOAD_PARAMETER_NAMES", "LOAD_PARAMETER_UNITS", "ema_load_parameters", "simulate_position"]

Array = NDArray[np.float64]

LOAD_PARAMETER_NAMES: tuple[str, ...] = ("mass_kg", "viscous_Ns_per_m", "coulomb_N", "offset_N")
LOAD_PARAMETER_UNITS: dict[str, str] = {
    "mass_kg": "kg",
    "viscous_Ns_per_m": "N s/m",
    "coulomb_N": "N",
    "offset_N": "N",
}


def ema_load_parameters(
    J: float, D: float, Kt: float, gear_ratio: float, screw_lead_m: float, coulomb_nm: float = 0.0
) -> dict[str, float]:
    """The load-side parameters of an EMA from its motor-side ones (see the module docstring).

    Parameters
    ----------
    J : float
        Inertia at the motor shaft [kg m^2].
    D : float
        Viscous friction at the motor shaft [N m s/rad].
    Kt : float
        Torque constant [N m/A].
    gear_ratio : float
        N, motor revolutions per screw revolution.
    screw_lead_m : float
        Screw lead [m].
    coulomb_nm : float
        Coulomb friction torque at the motor shaft [N m].

    Returns
    -------
    dict
        ``mass_kg``, ``viscous_Ns_per_m``, ``coulomb_N``, ``offset_N`` (0) and ``force_per_unit``
        [N/A].

    Examples
    --------
    >>> p = ema_load_parameters(1e-4, 3e-4, 0.05, 10.0, 0.005)
    >>> round(p["mass_kg"]), round(p["viscous_Ns_per_m"]), round(p["force_per_unit"], 1)
    (15791, 47374, 628.3)
    """
    r = 2.0 * math.pi * gear_ratio / screw_lead_m
    return {
        "mass_kg": J * r * r,
        "viscous_Ns_per_m": D * r * r,
        "coulomb_N": coulomb_nm * r,
        "offset_N": 0.0,
        "force_per_unit": Kt * r,
    }


Samples = ArrayLike | Sequence[float | None]


def _as_array(x: Samples) -> Array:
    if isinstance(x, list):
        x = [np.nan if v is None else v for v in x]
    return np.asarray(x, dtype=float).ravel()


# --- the model ------------------------------------------------------------------------------


def _coefficients(alpha: float, dt: float) -> tuple[float, float, float]:
    """``a, k1, k2`` of the exact ZOH (see the module docstring)."""
    x = alpha * dt
    if abs(x) < 1e-6:  # series near alpha = 0 (pure double integrator)
        k1 = dt * (1 - x / 2 + x * x / 6)
        k2 = dt * dt * (0.5 - x / 6 + x * x / 24)
        return 1 - x + x * x / 2, k1, k2
    a = math.exp(-x)
    k1 = (1 - a) / alpha
    return a, k1, (dt - k1) / alpha


def _velocity_response(alpha: float, dt: float, f: Array, n: int) -> tuple[Array, Array]:
    """Velocity from rest and the position increments ``x(k) - x(k-1)`` for the input ``f``.

    ``f`` has shape (m, n) (one row per input); returns arrays of the same shape.
    """
    a, k1, k2 = _coefficients(alpha, dt)
    # v(k) = a v(k-1) + k1 f(k-1); dx(k) = x(k) - x(k-1) = k1 v(k-1) + k2 f(k-1)
    v = signal.lfilter([0.0, k1], [1.0, -a], f, axis=-1)
    dx = np.empty_like(v)
    dx[:, 0] = 0.0
    np.multiply(v[:, :-1], k1, out=dx[:, 1:])
    dx[:, 1:] += k2 * f[:, :-1]
    return v, dx


def _free_response(alpha: float, dt: float, n: int) -> tuple[Array, Array]:
    """Velocity and position of the model from ``v(0) = 1`` [m/s] with no input (closed form)."""
    a, k1, _ = _coefficients(alpha, dt)
    decay: Array = np.exp(np.arange(n) * (-alpha * dt))
    pos = np.asarray((1.0 - decay) * (k1 / (1.0 - a)) if a != 1.0 else np.arange(n) * dt, dtype=float)
    return decay, pos


def _basis(alpha: float, dt: float, u: Array, s: Array) -> tuple[Array, Array]:
    """Position and velocity responses to the five linear parameters, shape (5, n) each.

    Rows: ``beta`` (demand), ``gamma`` (minus the friction sign), ``delta`` (minus one),
    ``x0`` (one), ``v0`` (initial velocity).
    """
    n = u.size
    inputs = np.empty((3, n))
    inputs[0] = u
    np.negative(s, out=inputs[1])
    inputs[2] = -1.0
    v, dx = _velocity_response(alpha, dt, inputs, n)
    pos = np.empty((5, n))
    np.cumsum(dx, axis=-1, out=pos[:3])
    pos[3] = 1.0
    vel = np.empty((5, n))
    vel[:3] = v
    vel[3] = 0.0
    vel[4], pos[4] = _free_response(alpha, dt, n)
    return pos, vel


def _friction_shape(v: Array, band: float) -> Array:
    return np.clip(v / band, -1.0, 1.0)


def simulate_position(
    parameters: dict[str, float],
    demand: Samples,
    rate_hz: float,
    force_per_unit: float,
    *,
    x0: float = 0.0,
    v0: float = 0.0,
    v_band: float | None = None,
    sweeps: int = 5,
) -> tuple[Array, Array]:
    """Simulate the model's position and velocity from a demand (open loop).

    Parameters
    ----------
    parameters : dict
        ``mass_kg``, ``viscous_Ns_per_m``, ``coulomb_N``, ``offset_N`` [SI].
    demand : array_like, shape (n,)
        Demand [unit of the demand], held over each sample.
    rate_hz : float
        Sample rate [Hz].
    force_per_unit : float
        Force at the load per unit of demand [N/unit].
    x0, v0 : float
        Initial position [m] and velocity [m/s].
    v_band : float, optional
        Velocity band of the smoothed sign [m/s] (default: 1e-3 of the peak simulated speed).
    sweeps : int
        Fixed-point sweeps over the friction sign.

    Returns
    -------
    x, v : ndarray, shape (n,)
        Position [m] and velocity [m/s].
    """
    u = _as_array(demand)
    dt = 1.0 / rate_hz
    m = parameters["mass_kg"]
    alpha = parameters["viscous_Ns_per_m"] / m
    lin = np.array(
        [force_per_unit / m, parameters["coulomb_N"] / m, parameters["offset_N"] / m, x0, v0], dtype=float
    )
    s = np.zeros(u.size)
    x = v = np.zeros(u.size)
    for _ in range(max(1, sweeps)):
        pos, vel = _basis(alpha, dt, u, s)
        x, v = lin @ pos, lin @ vel
        band = v_band if v_band is not None else max(1e-3 * float(np.max(np.abs(v))), 1e-12)
        s = _friction_shape(v, band)
    return x, v

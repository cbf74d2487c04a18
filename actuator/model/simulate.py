"""Simulator of the actuator: ZOH voltage input, drive limits, Coulomb friction, sensor noise, ADC.

The linear plant is stepped exactly (ZOH discretisation). With Coulomb friction or an active
current limit the simulation runs on sub-steps, each exact for the linear part with the friction
torque held over the sub-step, with stick-slip at zero speed. Optionally the sensors sample with
a timing jitter (an effect outside the estimator's model).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from actuator.model.params import (
    REFERENCE_CONSTANTS,
    REFERENCE_LIMITS,
    Constants,
    DriveLimits,
    PhysicalParams,
)
from actuator.model.statespace import state_space, zoh

__all__ = ["Quantisation", "SensorNoise", "Trajectory", "simulate"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviation of the white Gaussian noise on each sensor.

    Parameters
    ----------
    i : float
        Current sensor [A].
    w : float
        Speed sensor [rad/s].
    x : float
        Position sensor [m].
    """

    i: float = 0.05
    w: float = 1.0
    x: float = 1.0e-6

    def scaled(self, factor: float) -> SensorNoise:
        """All three noise levels multiplied by ``factor``."""
        return SensorNoise(self.i * factor, self.w * factor, self.x * factor)


@dataclass(frozen=True)
class Quantisation:
    """ADC resolution (one least-significant bit) of each sensor; None leaves a sensor exact.

    Parameters
    ----------
    i : float or None
        Current LSB [A], e.g. 40 A / 4096 for a 12-bit converter over +/-20 A.
    w : float or None
        Speed LSB [rad/s].
    x : float or None
        Position LSB [m].
    """

    i: float | None = 20.0 / 2048
    w: float | None = 0.5
    x: float | None = 1.0e-6


@dataclass
class Trajectory:
    """Simulated time histories at the sample instants ``t_k = k / rate``.

    ``*_true`` are the plant states; ``i``, ``w``, ``x`` are what the sensors report. The outputs
    at sample k are measured before the input ``u[k]`` is applied (ZOH, one-sample delay).
    """

    t: Array
    u: Array
    u_motor: Array
    i_true: Array
    w_true: Array
    x_true: Array
    i: Array = field(default_factory=lambda: np.zeros(0))
    w: Array = field(default_factory=lambda: np.zeros(0))
    x: Array = field(default_factory=lambda: np.zeros(0))
    current_limited: bool = False


def simulate(
    p: PhysicalParams,
    u: Array,
    rate_hz: float,
    *,
    constants: Constants = REFERENCE_CONSTANTS,
    limits: DriveLimits = REFERENCE_LIMITS,
    coulomb_nm: float = 0.0,
    noise: SensorNoise | None = None,
    quantisation: Quantisation | None = None,
    seed: int = 0,
    substeps: int = 10,
    jitter_s: float = 0.0,
) -> Trajectory:
    """Simulate the actuator from rest for an amplifier input sequence.

    Parameters
    ----------
    p : PhysicalParams
        True plant parameters [SI].
    u : ndarray, shape (n,)
        Amplifier input [V], held over each sample period.
    rate_hz : float
        Sample rate [Hz].
    constants : Constants
        Amplifier gain, gear ratio, screw lead.
    limits : DriveLimits
        The motor voltage ``Ag u`` is clipped to the supply; the current is clamped to the limit.
    coulomb_nm : float
        Coulomb friction torque at the motor shaft [N m] (0: viscous friction only).
    noise : SensorNoise or None
        Sensor noise (None: exact measurements).
    quantisation : Quantisation or None
        ADC resolution applied after the noise (None: no quantisation).
    seed : int
        Seed of the sensor noise.
    substeps : int
        Sub-steps per sample for the non-linear path.
    jitter_s : float
        Timing jitter of the node's sample instants about ``k / rate`` [s] (white, Gaussian,
        clipped to a quarter period; 0: exact). As in a node that reads its sensors and then
        applies ``u[k]`` at each tick of a jittery loop, both the readings and the input updates
        happen at ``k / rate + d_k``; the record keeps the nominal ``u``. To first order in
        ``d_k``. The seed follows ``seed``.

    Returns
    -------
    Trajectory
    """
    u = np.asarray(u, dtype=float)
    dt = 1.0 / rate_hz
    u_motor = np.clip(constants.amplifier_gain * u, -limits.supply_v, limits.supply_v)
    applied = u_motor if jitter_s <= 0.0 else _jitter_input(u_motor, dt, jitter_s, seed)
    states = None
    if coulomb_nm == 0.0:
        states = _linear_response(p, constants, applied, dt)
        if np.max(np.abs(states[0])) > limits.current_limit_a:
            states = None
    if states is None:
        states = _nonlinear_response(p, constants, applied, dt, limits, coulomb_nm, substeps)
    limited = bool(np.max(np.abs(states[0]), initial=0.0) >= limits.current_limit_a * (1.0 - 1e-9))
    traj = Trajectory(
        t=np.arange(u.size, dtype=float) * dt,
        u=u,
        u_motor=u_motor,
        i_true=states[0],
        w_true=states[1],
        x_true=states[2],
        current_limited=limited,
    )
    sampled = states
    if jitter_s > 0.0:
        sampled = _jittered(p, constants, states, u_motor, dt, jitter_s, seed)
    traj.i, traj.w, traj.x = _measure(sampled, noise, quantisation, seed)
    return traj


def _jitter(n: int, dt: float, jitter_s: float, seed: int) -> Array:
    """The offsets ``d_k`` of the sample instants [s], white Gaussian clipped to dt/4."""
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    out: Array = np.clip(jitter_s * rng.standard_normal(n), -0.25 * dt, 0.25 * dt)
    return out


def _jittered(
    p: PhysicalParams, c: Constants, states: Array, u_motor: Array, dt: float, jitter_s: float, seed: int
) -> Array:
    """The states at the jittered instants ``t_k + d_k``, to first order in ``d_k``.

    ``states`` come from the input as actually applied (`_jitter_input`); until ``t_k + d_k`` the
    previous period's input acts, so the state moves on with it from ``t_k``.
    """
    d = _jitter(states.shape[1], dt, jitter_s, seed)
    A, B, _ = state_space(p, Constants(1.0, c.gear_ratio, c.screw_lead_m))
    previous = np.concatenate([[0.0], u_motor[:-1]])
    out: Array = states + d * (A @ states + B @ previous[None, :])
    return out


def _jitter_input(u_motor: Array, dt: float, jitter_s: float, seed: int) -> Array:
    """The input as applied when each update happens at its jittered sample instant.

    Period k then starts ``d_k`` late: over its nominal span the mean input is, to first order,
    ``u_k + (u_(k-1) - u_k) d_k / dt`` (and the next period's delay is the next sample's).
    """
    d = _jitter(u_motor.size, dt, jitter_s, seed)
    previous = np.concatenate([[0.0], u_motor[:-1]])
    out: Array = u_motor + (previous - u_motor) * d / dt
    return out


def _linear_response(p: PhysicalParams, c: Constants, u_motor: Array, dt: float) -> Array:
    """Exact ZOH response from rest of ``[I, w, x]``, shape (3, n); ``u_motor`` is in volts.

    The recursion ``x[k+1] = Ad x[k] + Bd u[k]`` (what `scipy.signal.dlsim` computes, with
    ``y[k] = x[k]``: the sample before ``u[k]`` acts) on Python floats: about 15 times faster than
    dlsim, which calls into numpy twice per sample.
    """
    A, B, _ = state_space(p, Constants(1.0, c.gear_ratio, c.screw_lead_m))
    Ad, Bd = zoh(A, B, dt)
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = Ad.tolist()
    b0, b1, b2 = Bd[:, 0].tolist()
    rows: list[tuple[float, float, float]] = []
    x0 = x1 = x2 = 0.0
    for v in u_motor.tolist():
        rows.append((x0, x1, x2))
        x0, x1, x2 = (
            a00 * x0 + a01 * x1 + a02 * x2 + b0 * v,
            a10 * x0 + a11 * x1 + a12 * x2 + b1 * v,
            a20 * x0 + a21 * x1 + a22 * x2 + b2 * v,
        )
    return np.array(rows, dtype=float).reshape(-1, 3).T.copy()


def _nonlinear_response(
    p: PhysicalParams,
    c: Constants,
    u_motor: Array,
    dt: float,
    limits: DriveLimits,
    coulomb_nm: float,
    substeps: int,
) -> Array:
    """Sub-stepped response with Coulomb friction (stick-slip) and the current clamp."""
    h = dt / substeps
    A, B, _ = state_space(p, Constants(1.0, c.gear_ratio, c.screw_lead_m))
    Bt = np.hstack([B, np.array([[0.0], [-1.0 / p.J], [0.0]])])  # inputs: volts, friction torque
    Ad, Bd = zoh(A, Bt, h)
    # Stuck shaft: only the current moves, dI/dt = (-R I + u) / L.
    ei = float(np.exp(-p.R / p.L * h))
    bi = (1.0 - ei) / p.R
    ad = Ad.tolist()
    bd = Bd.tolist()
    imax = limits.current_limit_a
    n = u_motor.size
    out = np.zeros((3, n))
    i_, w_, x_ = 0.0, 0.0, 0.0
    for k in range(n):
        out[0, k], out[1, k], out[2, k] = i_, w_, x_
        v = float(u_motor[k])
        for _ in range(substeps):
            drive = p.Kt * i_
            if w_ == 0.0 and abs(drive) <= coulomb_nm:
                i_ = ei * i_ + bi * v
            else:
                direction = np.sign(w_) if w_ != 0.0 else np.sign(drive)
                tf = coulomb_nm * direction
                i_n = ad[0][0] * i_ + ad[0][1] * w_ + bd[0][0] * v + bd[0][1] * tf
                w_n = ad[1][0] * i_ + ad[1][1] * w_ + bd[1][0] * v + bd[1][1] * tf
                x_ += ad[2][0] * i_ + (ad[2][1]) * w_ + bd[2][0] * v + bd[2][1] * tf
                if coulomb_nm > 0.0 and w_n * direction < 0.0:
                    w_n = 0.0  # friction cannot reverse the motion: the shaft sticks
                i_, w_ = i_n, w_n
            i_ = min(max(i_, -imax), imax)
    return out


def _measure(
    states: Array, noise: SensorNoise | None, quantisation: Quantisation | None, seed: int
) -> tuple[Array, Array, Array]:
    """Sensor readings: truth plus seeded white noise, then ADC rounding."""
    rng = np.random.default_rng(seed)
    stds = (noise.i, noise.w, noise.x) if noise is not None else (0.0, 0.0, 0.0)
    lsbs = (quantisation.i, quantisation.w, quantisation.x) if quantisation is not None else (None,) * 3
    meas = []
    for row, std, lsb in zip(states, stds, lsbs, strict=True):
        y = row + std * rng.standard_normal(row.size) if std > 0 else row.copy()
        if lsb:
            y = lsb * np.round(y / lsb)
        meas.append(y)
    return meas[0], meas[1], meas[2]

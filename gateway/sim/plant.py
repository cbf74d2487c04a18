"""The physics inside a simulated node: the common model stepped by a voltage or a current demand.

`Plant` is the interface a node drives: ``step(demand, dt)`` holds a `VoltageDemand` (amplifier
input, open loop: the perturbation test) or a `CurrentDemand` (the drive's own current loop
closes on it: the mode a position loop on the gateway uses) over ``dt`` seconds. `ModelPlant`
implements both on the common model of `actuator.model.statespace`; another implementation (say the PI drive
of `actuator.model.drive`) can be given to a node instead without touching the node.

`Sensors` turns the true state into readings: white noise, ADC rounding and the sensor faults of
`actuator.model.drive.SensorFault`, in the node's own time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol, TypeAlias

import numpy as np
from numpy.typing import NDArray

from actuator.model.drive import SensorChannel, SensorFault
from actuator.model.params import (
    REFERENCE_CONSTANTS,
    REFERENCE_LIMITS,
    Constants,
    DriveLimits,
    PhysicalParams,
)
from actuator.model.simulate import Quantisation, SensorNoise
from actuator.model.statespace import state_space, zoh

__all__ = [
    "CurrentDemand",
    "Demand",
    "ModelPlant",
    "Plant",
    "PlantState",
    "Sensors",
    "VoltageDemand",
]


@dataclass(frozen=True)
class VoltageDemand:
    """Hold the amplifier input at ``u`` [V]; the motor sees ``Ag u`` clipped to the supply."""

    u: float


@dataclass(frozen=True)
class CurrentDemand:
    """Ask the drive's current loop for ``i`` [A] (clamped to the current limit)."""

    i: float


Demand: TypeAlias = VoltageDemand | CurrentDemand


@dataclass(frozen=True)
class PlantState:
    """True motor current [A], shaft speed [rad/s] and ballscrew position [m]."""

    i: float
    w: float
    x: float


class Plant(Protocol):
    """What a simulated node needs of its physics."""

    constants: Constants
    limits: DriveLimits

    @property
    def state(self) -> PlantState:
        """The true state now."""
        ...

    def set_params(self, params: PhysicalParams) -> None:
        """Change the physical parameters (ageing) from now on."""
        ...

    def step(self, demand: Demand, dt: float) -> None:
        """Hold ``demand`` over ``dt`` seconds and advance the state."""
        ...

    def settle(self) -> None:
        """Jump to rest (zero current and speed, position kept): the drive has been off long enough."""
        ...

    def enable_current_loop(self) -> None:
        """The drive enables its current loop (from Off): its integrator starts bumpless."""
        ...


@dataclass(frozen=True)
class _Discrete:
    """Exact ZOH matrices of one plant at one step length, as nested lists (fast scalar access)."""

    ad: list[list[float]]
    bd: list[list[float]]  # columns: motor volts, friction torque


@lru_cache(maxsize=256)
def _discrete(p: PhysicalParams, gear_ratio: float, lead_m: float, h: float) -> _Discrete:
    A, B, _ = state_space(p, Constants(1.0, gear_ratio, lead_m))
    Bt = np.hstack([B, np.array([[0.0], [-1.0 / p.J], [0.0]])])
    Ad, Bd = zoh(A, Bt, h)
    return _Discrete(Ad.tolist(), Bd.tolist())


@dataclass(frozen=True)
class _CurrentLoopMap:
    """A whole control period of the PI current loop and the linear motor, as matrices.

    On ``s = [i, w, x, z, i_demand]`` (``z`` the PI integrator): ``after @ s`` is the state after
    the period; ``volts @ s`` the voltage at each sub-step and ``currents @ s`` the current after
    each. Valid while no sub-step saturates the voltage or the current (the caller checks both).
    """

    after: NDArray[np.float64]
    volts: NDArray[np.float64]
    currents: NDArray[np.float64]


@lru_cache(maxsize=256)
def _current_loop_map(
    p: PhysicalParams, gear_ratio: float, lead_m: float, h: float, substeps: int, kp: float, ki: float
) -> _CurrentLoopMap:
    d = _discrete(p, gear_ratio, lead_m, h)
    a, b = d.ad, d.bd
    m = np.array(
        [
            [a[0][0] - b[0][0] * kp, a[0][1], 0.0, b[0][0], b[0][0] * kp],
            [a[1][0] - b[1][0] * kp, a[1][1], 0.0, b[1][0], b[1][0] * kp],
            [a[2][0] - b[2][0] * kp, a[2][1], 1.0, b[2][0], b[2][0] * kp],
            [-ki * h, 0.0, 0.0, 1.0, ki * h],
            [0.0, 0.0, 0.0, 0.0, 1.0],
        ]
    )
    v_row = np.array([-kp, 0.0, 0.0, 1.0, kp])
    power = np.eye(5)
    volts, currents = [], []
    for _ in range(substeps):
        volts.append(v_row @ power)
        power = m @ power
        currents.append(power[0].copy())
    return _CurrentLoopMap(power, np.array(volts), np.array(currents))


class ModelPlant:
    """The common model with the drive's limits, Coulomb friction and a PI current loop.

    Parameters
    ----------
    params : PhysicalParams
        True parameters [SI].
    constants : Constants
        Amplifier gain, gear ratio, screw lead.
    limits : DriveLimits
        Supply (motor voltage clip) and current limit (the current is clamped to it).
    coulomb_nm : float
        Coulomb friction at the motor shaft [N m]; with it the step is sub-stepped with
        stick-slip at zero speed, as in `actuator.model.simulate`.
    current_loop_hz : float
        Bandwidth of the PI current loop used for `CurrentDemand` [Hz]; its gains cancel the
        electrical pole of the parameters given at construction (the drive's nameplate).
    substeps : int
        Sub-steps per step on the non-linear paths and for the current loop.

    Notes
    -----
    With no Coulomb friction and the current within its limit a voltage step is the exact ZOH
    step of the linear model, so a test run on a node reproduces `actuator.model.simulate.simulate`.
    """

    def __init__(
        self,
        params: PhysicalParams,
        *,
        constants: Constants = REFERENCE_CONSTANTS,
        limits: DriveLimits = REFERENCE_LIMITS,
        coulomb_nm: float = 0.0,
        current_loop_hz: float = 500.0,
        substeps: int = 10,
    ) -> None:
        if coulomb_nm < 0:
            raise ValueError(f"coulomb_nm cannot be negative, got {coulomb_nm}")
        self.constants = constants
        self.limits = limits
        self.params = params
        self.coulomb_nm = float(coulomb_nm)
        self.substeps = int(substeps)
        wc = 2.0 * math.pi * current_loop_hz
        self._kp = params.L * wc
        self._ki = params.R * wc
        self._z = 0.0  # PI integrator [V]
        self._i = self._w = self._x = 0.0

    @property
    def state(self) -> PlantState:
        """The true state now."""
        return PlantState(self._i, self._w, self._x)

    def set_params(self, params: PhysicalParams) -> None:
        """New true parameters from now on (the current loop keeps its nameplate gains)."""
        self.params = params

    def settle(self) -> None:
        """Zero current and speed, the position kept (the end of a long rest)."""
        self._i = self._w = 0.0
        self._z = 0.0

    def enable_current_loop(self) -> None:
        """Start the PI integrator at the voltage that holds the present current at the present
        speed (``R i + Ke w``, nameplate gains): no bump, so the loop answers its first demand as
        the first-order lag it is designed to be, as a drive that enables with back-emf feedforward.
        A stale integrator from before an Off would kick the current."""
        p = self.params
        self._z = p.R * self._i + p.Ke * self._w

    def step(self, demand: Demand, dt: float) -> None:
        """Hold a demand over ``dt`` [s]."""
        if isinstance(demand, VoltageDemand):
            self._step_voltage(demand.u, dt)
        else:
            self._step_current(demand.i, dt)

    def _mats(self, h: float) -> _Discrete:
        c = self.constants
        return _discrete(self.params, c.gear_ratio, c.screw_lead_m, h)

    def _step_voltage(self, u: float, dt: float) -> None:
        vmax = self.limits.supply_v
        v = min(max(self.constants.amplifier_gain * u, -vmax), vmax)
        if self.coulomb_nm == 0.0:
            m = self._mats(dt)
            ad, bd = m.ad, m.bd
            i_, w_, x_ = self._i, self._w, self._x
            i_n = ad[0][0] * i_ + ad[0][1] * w_ + bd[0][0] * v
            if abs(i_n) <= self.limits.current_limit_a:
                self._w = ad[1][0] * i_ + ad[1][1] * w_ + bd[1][0] * v
                self._x = x_ + ad[2][0] * i_ + ad[2][1] * w_ + bd[2][0] * v
                self._i = i_n
                return
        h = dt / self.substeps
        for _ in range(self.substeps):
            self._substep(v, h)

    def _step_current(self, i_demand: float, dt: float) -> None:
        imax = self.limits.current_limit_a
        demand = min(max(i_demand, -imax), imax)
        if self.coulomb_nm == 0.0 and self._step_current_linear(demand, dt):
            return
        self._step_current_substeps(demand, dt)

    def _step_current_substeps(self, demand: float, dt: float) -> None:
        """The drive's PI current loop, one sub-step at a time (saturation, Coulomb friction)."""
        vmax = self.limits.supply_v
        h = dt / self.substeps
        for _ in range(self.substeps):
            err = demand - self._i
            v = self._kp * err + self._z
            if -vmax < v < vmax:
                self._z += self._ki * h * err
            else:  # anti-windup: hold the integrator while the voltage saturates
                v = min(max(v, -vmax), vmax)
            self._substep(v, h)

    def _step_current_linear(self, demand: float, dt: float) -> bool:
        """The period in three small matrix products when nothing saturates (the usual case).

        Returns False, having changed nothing, when a sub-step would saturate the voltage or the
        current: the caller then takes the sub-steps one by one. Exactly the sub-stepped result
        otherwise (same arithmetic, regrouped).
        """
        c = self.constants
        m = _current_loop_map(
            self.params, c.gear_ratio, c.screw_lead_m, dt / self.substeps, self.substeps, self._kp, self._ki
        )
        s = np.array([self._i, self._w, self._x, self._z, demand])
        vmax, imax = self.limits.supply_v, self.limits.current_limit_a
        if np.abs(m.volts @ s).max() >= vmax or np.abs(m.currents @ s).max() > imax:
            return False
        i, w, x, z, _ = (m.after @ s).tolist()
        self._i, self._w, self._x, self._z = i, w, x, z
        return True

    def _substep(self, v: float, h: float) -> None:
        """One sub-step with Coulomb friction held over it, stick-slip and the current clamp."""
        m = self._mats(h)
        ad, bd = m.ad, m.bd
        i_, w_ = self._i, self._w
        tc = self.coulomb_nm
        drive = self.params.Kt * i_
        if tc > 0.0 and w_ == 0.0 and abs(drive) <= tc:
            # stuck shaft: only the current moves, dI/dt = (-R I + v) / L
            p = self.params
            e = math.exp(-p.R / p.L * h)
            i_n, w_n = e * i_ + (1.0 - e) / p.R * v, 0.0
        else:
            direction = (1.0 if w_ > 0.0 else -1.0) if w_ != 0.0 else (1.0 if drive >= 0.0 else -1.0)
            tf = tc * direction
            i_n = ad[0][0] * i_ + ad[0][1] * w_ + bd[0][0] * v + bd[0][1] * tf
            w_n = ad[1][0] * i_ + ad[1][1] * w_ + bd[1][0] * v + bd[1][1] * tf
            self._x += ad[2][0] * i_ + ad[2][1] * w_ + bd[2][0] * v + bd[2][1] * tf
            if tc > 0.0 and w_n * direction < 0.0:
                w_n = 0.0  # friction cannot reverse the motion: the shaft sticks
        imax = self.limits.current_limit_a
        self._i = min(max(i_n, -imax), imax)
        self._w = w_n


class Sensors:
    """Current, speed and position sensors of a node.

    Parameters
    ----------
    noise : SensorNoise or None
        White-noise standard deviations (None: exact readings).
    quantisation : Quantisation or None
        ADC rounding after the noise (None: none).
    faults : sequence of SensorFault
        Faults of the readings, in the node's time [s].
    seed : int
        Seed of the noise (one independent stream per sensor).
    """

    def __init__(
        self,
        noise: SensorNoise | None = None,
        quantisation: Quantisation | None = None,
        faults: Sequence[SensorFault] = (),
        seed: int = 0,
    ) -> None:
        # Three noise streams, and three for noise faults (adding one leaves the base noise as it was).
        streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(6)]
        stds = (noise.i, noise.w, noise.x) if noise is not None else (0.0, 0.0, 0.0)
        lsbs = (quantisation.i, quantisation.w, quantisation.x) if quantisation else (None,) * 3
        names = ("current", "velocity", "position")
        self._ch = [
            SensorChannel(std, lsb, [f for f in faults if f.sensor == name], streams[n], streams[3 + n])
            for n, (name, std, lsb) in enumerate(zip(names, stds, lsbs, strict=True))
        ]

    def read(self, state: PlantState, t: float) -> tuple[float, float, float]:
        """Readings of current [A], speed [rad/s] and position [m] at time ``t`` [s]."""
        ci, cw, cx = self._ch
        return ci.read(state.i, t), cw.read(state.w, t), cx.read(state.x, t)

"""The plant seen by the position loop: the common model behind the drive's own PI current loop.

The gateway sends a current demand; the drive closes a fast digital PI current loop on its own
(healthy) current sensor and applies a voltage limited to the supply. This module simulates that
drive in simulated time: the current demand is clamped to the current limit and held over one
control period; the PI runs at ``substeps`` times the control rate with the voltage held over each
sub-step; each sub-step is exact for the linear electro-mechanics (ZOH), with optional Coulomb
friction held over the sub-step and stick-slip at zero speed, as in `actuator.model.simulate`.

The position-loop design treats this current loop as ideal (the paper's simplification); the
simulation keeps its dynamics, so the difference is a model error the design must tolerate.

What the gateway receives are the sensor readings of current, speed and position: the truth plus
seeded white noise, optional ADC rounding, then the sensor faults (`SensorFault`). Faults act on
the readings only; the drive's internal current loop keeps working.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from actuator.model.params import (
    REFERENCE,
    REFERENCE_CONSTANTS,
    REFERENCE_LIMITS,
    Constants,
    DriveLimits,
    PhysicalParams,
)
from actuator.model.simulate import Quantisation, SensorNoise
from actuator.model.statespace import state_space, zoh

__all__ = [
    "FAULT_KINDS",
    "SENSORS",
    "CurrentLoop",
    "Drive",
    "FaultKind",
    "Reading",
    "Sensor",
    "SensorChannel",
    "SensorFault",
    "fault_magnitude",
]

Sensor = Literal["current", "velocity", "position"]
FaultKind = Literal["loss", "stuck", "bias", "drift", "noise", "gain"]
SENSORS: tuple[Sensor, ...] = ("current", "velocity", "position")
FAULT_KINDS: tuple[FaultKind, ...] = ("loss", "stuck", "bias", "drift", "noise", "gain")

_NOISE_BLOCK = 4096  # noise samples drawn at a time: one generator call per block, not per read


def fault_magnitude(kind: str, magnitude: float | None) -> float:
    """The magnitude of a fault of ``kind``, checked; None gives the kind's neutral default.

    The one place the kinds' rules live, for every way of describing a fault (the scenario file,
    ``ema gateway --sensor-fault``): a gain defaults to 1 (a factor), the others to 0; a loss or a
    stuck reading takes no magnitude; a noise standard deviation is not negative.

    Raises
    ------
    ValueError
        ``magnitude: ...`` saying what is wrong (the caller prefixes where it was given).
    """
    if magnitude is None:
        return 1.0 if kind == "gain" else 0.0
    if kind in ("loss", "stuck") and magnitude != 0.0:
        raise ValueError(f"magnitude: kind {kind!r} takes no magnitude (or 0), got {magnitude!r}")
    if kind == "noise" and magnitude < 0.0:
        raise ValueError(f"magnitude: a noise standard deviation must be >= 0, got {magnitude!r}")
    return magnitude


@dataclass(frozen=True)
class SensorFault:
    """A fault of one sensor's reading over ``[start_s, end_s)``.

    Parameters
    ----------
    sensor : {"current", "velocity", "position"}
        The faulty sensor.
    kind : {"loss", "stuck", "bias", "drift", "noise", "gain"}
        ``loss``: reads 0; ``stuck``: holds the reading of its first faulty sample; ``bias``:
        adds ``magnitude``; ``drift``: adds ``magnitude * (t - start_s)``; ``noise``: adds white
        noise of standard deviation ``magnitude``; ``gain``: multiplies by ``magnitude``.
    start_s : float
        First faulty instant [s].
    end_s : float
        The sensor is healthy again from this instant [s] (``inf``: never).
    magnitude : float
        In the sensor's unit: A, rad/s or m (per second for a drift; a factor for a gain).
    every_s : float
        Repeat period [s] (``inf``: once): the fault then acts over ``[start_s, end_s)`` and every
        ``every_s`` after (a live demo that shows detection again and again).
    """

    sensor: Sensor
    kind: FaultKind
    start_s: float
    end_s: float = math.inf
    magnitude: float = 0.0
    every_s: float = math.inf

    def since(self, t: float) -> float:
        """Time since the fault (this repetition of it) began [s]; negative before the first."""
        if t < self.start_s or math.isinf(self.every_s):
            return t - self.start_s
        return (t - self.start_s) % self.every_s

    def active(self, t: float) -> bool:
        """Whether the fault acts at time ``t`` [s]."""
        return 0.0 <= self.since(t) < self.end_s - self.start_s


@dataclass(frozen=True)
class CurrentLoop:
    """The drive's digital PI current loop.

    Parameters
    ----------
    bandwidth_hz : float
        Closed-loop bandwidth [Hz]. The gains cancel the electrical pole of the drive's nameplate
        parameters: ``Kp = L w_c``, ``Ki = R w_c`` with ``w_c = 2 pi bandwidth``, so with a matched
        nameplate the loop is first order with time constant ``1 / w_c``.
    substeps : int
        Current-loop updates per control period (10 at 1 kHz: a 10 kHz current loop).
    """

    bandwidth_hz: float = 500.0
    substeps: int = 10

    @property
    def time_constant_s(self) -> float:
        """Nominal closed-loop time constant ``1 / (2 pi bandwidth)`` [s]."""
        return 1.0 / (2.0 * math.pi * self.bandwidth_hz)


@dataclass(frozen=True)
class Reading:
    """One sample of the three sensors as the gateway receives it.

    Attributes
    ----------
    t : float
        Sample instant [s].
    i : float
        Current reading [A].
    w : float
        Speed reading [rad/s].
    x : float
        Position reading [m].
    """

    t: float
    i: float
    w: float
    x: float


class SensorChannel:
    """Noise, rounding and faults of one sensor; seeded, with its noise drawn in blocks."""

    def __init__(
        self,
        std: float,
        lsb: float | None,
        faults: Sequence[SensorFault],
        rng: np.random.Generator,
        fault_rng: np.random.Generator,
    ) -> None:
        self.std = std
        self.lsb = lsb
        self.faults = tuple(faults)
        self._rng = rng
        self._fault_rng = fault_rng
        self._block: list[float] = []
        self._fault_block: list[float] = []
        self._stuck: dict[int, float] = {}

    def _gauss(self) -> float:
        if not self._block:
            self._block = self._rng.standard_normal(_NOISE_BLOCK).tolist()
        return self._block.pop()

    def read(self, truth: float, t: float) -> float:
        y = truth + self.std * self._gauss() if self.std > 0.0 else truth
        if self.lsb:
            y = self.lsb * round(y / self.lsb)
        for n, fault in enumerate(self.faults):
            if fault.active(t):
                y = self._apply(n, fault, y, t)
            else:
                self._stuck.pop(n, None)
        return y

    def _apply(self, n: int, fault: SensorFault, y: float, t: float) -> float:
        kind = fault.kind
        if kind == "loss":
            return 0.0
        if kind == "stuck":
            return self._stuck.setdefault(n, y)
        if kind == "bias":
            return y + fault.magnitude
        if kind == "drift":
            return y + fault.magnitude * fault.since(t)
        if kind == "gain":
            return y * fault.magnitude
        # noise: a separate stream, so that adding a noise fault leaves the base noise unchanged
        if not self._fault_block:
            self._fault_block = self._fault_rng.standard_normal(_NOISE_BLOCK).tolist()
        return y + fault.magnitude * self._fault_block.pop()


class Drive:
    """The simulated actuator with its current loop, stepped one control period at a time.

    Parameters
    ----------
    params : PhysicalParams
        True plant [SI].
    rate_hz : float
        Control rate [Hz]: one `step` advances ``1 / rate_hz`` seconds.
    constants : Constants
        Known constants (the motor voltage is the PI output; ``amplifier_gain`` is not used).
    limits : DriveLimits
        Supply voltage and current limit.
    nameplate : PhysicalParams, optional
        Parameters the drive's PI is tuned for (default: the reference actuator); a plant that
        differs from its nameplate has a slower or faster current loop.
    current_loop : CurrentLoop
        Bandwidth and update rate of the PI.
    coulomb_nm : float
        Coulomb friction at the motor shaft [N m].
    noise : SensorNoise or None
        Sensor noise (None: exact readings).
    quantisation : Quantisation or None
        ADC rounding after the noise.
    faults : sequence of SensorFault
        Faults of the readings.
    seed : int
        Seed of the sensor noise.

    Examples
    --------
    >>> from actuator.model.params import REFERENCE
    >>> drive = Drive(REFERENCE, noise=None)
    >>> for _ in range(50):
    ...     drive.step(2.0)
    >>> round(drive.i, 2)  # on the demand, less the PI's lag behind the rising back-emf
    1.99
    """

    def __init__(
        self,
        params: PhysicalParams,
        *,
        rate_hz: float = 1000.0,
        constants: Constants = REFERENCE_CONSTANTS,
        limits: DriveLimits = REFERENCE_LIMITS,
        nameplate: PhysicalParams | None = None,
        current_loop: CurrentLoop | None = None,
        coulomb_nm: float = 0.0,
        noise: SensorNoise | None = None,
        quantisation: Quantisation | None = None,
        faults: Sequence[SensorFault] = (),
        seed: int = 0,
    ) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        if coulomb_nm < 0:
            raise ValueError(f"coulomb_nm cannot be negative, got {coulomb_nm}")
        self.params = params
        self.constants = constants
        self.limits = limits
        self.loop = current_loop or CurrentLoop()
        self.coulomb_nm = float(coulomb_nm)
        self.dt = 1.0 / rate_hz
        self._k = 0
        self.i = 0.0
        self.w = 0.0
        self.x = 0.0
        self._z = 0.0  # integrator of the PI [V]
        self._init_pi(nameplate or REFERENCE)
        self._init_plant()
        self._init_sensors(noise, quantisation, faults, seed)

    # --- set-up -------------------------------------------------------------------------------

    def _init_pi(self, nameplate: PhysicalParams) -> None:
        wc = 2.0 * math.pi * self.loop.bandwidth_hz
        self._kp = nameplate.L * wc
        self._ki_h = nameplate.R * wc * self.dt / self.loop.substeps

    def _init_plant(self) -> None:
        p, c = self.params, self.constants
        h = self.dt / self.loop.substeps
        A, B, _ = state_space(p, Constants(1.0, c.gear_ratio, c.screw_lead_m))
        Bt = np.hstack([B, np.array([[0.0], [-1.0 / p.J], [0.0]])])  # inputs: volts, friction torque
        Ad, Bd = zoh(A, Bt, h)
        self._ad = Ad.tolist()
        self._bd = Bd.tolist()
        # Stuck shaft: only the current moves, dI/dt = (-R I + v) / L.
        self._ei = math.exp(-p.R / p.L * h)
        self._bi = (1.0 - self._ei) / p.R

    def _init_sensors(
        self,
        noise: SensorNoise | None,
        quantisation: Quantisation | None,
        faults: Sequence[SensorFault],
        seed: int,
    ) -> None:
        streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(6)]
        stds = (noise.i, noise.w, noise.x) if noise is not None else (0.0, 0.0, 0.0)
        lsbs = (quantisation.i, quantisation.w, quantisation.x) if quantisation else (None,) * 3
        self._sensors = [
            SensorChannel(std, lsb, [f for f in faults if f.sensor == name], streams[n], streams[3 + n])
            for n, (name, std, lsb) in enumerate(zip(SENSORS, stds, lsbs, strict=True))
        ]

    # --- stepping -----------------------------------------------------------------------------

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self._k * self.dt

    def read(self) -> Reading:
        """The sensor readings at the present instant (noise, rounding and faults applied)."""
        t = self.t
        si, sw, sx = self._sensors
        return Reading(t, si.read(self.i, t), sw.read(self.w, t), sx.read(self.x, t))

    def step(self, i_demand: float) -> None:
        """Hold a current demand [A] over one control period and advance the plant.

        The demand is clamped to the current limit; the PI voltage to the supply, with the
        integrator frozen while the voltage saturates (the drive's own anti-windup).
        """
        imax = self.limits.current_limit_a
        vmax = self.limits.supply_v
        demand = min(max(float(i_demand), -imax), imax)
        kp, ki_h = self._kp, self._ki_h
        for _ in range(self.loop.substeps):
            err = demand - self.i
            v = kp * err + self._z
            if v > vmax:
                v = vmax
            elif v < -vmax:
                v = -vmax
            else:
                self._z += ki_h * err
            self._substep(v)
        self._k += 1

    def _substep(self, v: float) -> None:
        i_, w_ = self.i, self.w
        tc = self.coulomb_nm
        if tc == 0.0:
            ad, bd = self._ad, self._bd
            self.i = ad[0][0] * i_ + ad[0][1] * w_ + bd[0][0] * v
            self.w = ad[1][0] * i_ + ad[1][1] * w_ + bd[1][0] * v
            self.x += ad[2][0] * i_ + ad[2][1] * w_ + bd[2][0] * v
            return
        drive = self.params.Kt * i_
        if w_ == 0.0 and abs(drive) <= tc:
            self.i = self._ei * i_ + self._bi * v
            return
        direction = (1.0 if w_ > 0.0 else -1.0) if w_ != 0.0 else (1.0 if drive > 0.0 else -1.0)
        tf = tc * direction
        ad, bd = self._ad, self._bd
        i_n = ad[0][0] * i_ + ad[0][1] * w_ + bd[0][0] * v + bd[0][1] * tf
        w_n = ad[1][0] * i_ + ad[1][1] * w_ + bd[1][0] * v + bd[1][1] * tf
        self.x += ad[2][0] * i_ + ad[2][1] * w_ + bd[2][0] * v + bd[2][1] * tf
        if w_n * direction < 0.0:
            w_n = 0.0  # friction cannot reverse the motion: the shaft sticks
        self.i, self.w = i_n, w_n

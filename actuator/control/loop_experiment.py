"""The paper's section 4.1 experiment on the simulator: closed loop with PIP, steps and injected noise.

The actuator stays under position control (the PIP law designed from its nameplate) while the
position demand follows a repeating sequence of steps, and band-limited white noise is added to
the current demand the controller sends to the drive. What is recorded is what a gateway sees:
the current demand actually applied (after the drive's current limit) [A], the measured position
[m] and the position demand [m]. The drive keeps its own PI current loop (`actuator.model.drive.Drive`),
so the identification's "current loop is fast" assumption is a (small) model error, as on a rig.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from actuator.control.pip import PipController, design_pip
from actuator.identification import ema_load_parameters
from actuator.identification.signals import band_limited_noise
from actuator.model.drive import CurrentLoop, Drive
from actuator.model.params import (
    REFERENCE,
    REFERENCE_CONSTANTS,
    REFERENCE_LIMITS,
    Constants,
    DriveLimits,
    PhysicalParams,
)
from actuator.model.simulate import SensorNoise

__all__ = ["LoopExperiment", "LoopRecord", "effective_load_parameters", "run_loop_experiment"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LoopExperiment:
    """Design of the closed-loop identification experiment.

    Parameters
    ----------
    duration_s : float
        Length of the record [s].
    rate_hz : float
        Control and sample rate [Hz].
    step_m : float
        Height of the position steps [m] (demand ``0, +step, 0, -step, ..``).
    step_period_s : float
        Time between steps [s].
    noise_rms_a : float
        RMS of the band-limited noise added to the current demand [A].
    noise_bandwidth_hz : float
        Its bandwidth [Hz].
    wn_hz, zeta : float
        PIP specification of the loop that stays closed.
    band_m : float or None
        Keep the position within this distance of its demand [m]: the injected noise is muted
        while the measured position is outside the band (None: never muted). The recorded demand
        is what was applied, so the identification is unaffected by the muting.
    """

    duration_s: float = 10.0
    rate_hz: float = 1000.0
    step_m: float = 0.002
    step_period_s: float = 1.0
    noise_rms_a: float = 0.5
    noise_bandwidth_hz: float = 50.0
    wn_hz: float = 2.0
    zeta: float = 0.5
    band_m: float | None = None

    def injection(self, noise: float, x_meas: float, x_demand: float) -> float:
        """The current to inject now [A]: ``noise``, or 0 while the position is outside the band."""
        if self.band_m is not None and abs(x_meas - x_demand) > self.band_m:
            return 0.0
        return noise

    def position_demand(self, t: Array) -> Array:
        """The repeating step sequence ``0, +step, 0, -step`` [m] at times ``t`` [s]."""
        phase = np.floor(t / self.step_period_s).astype(int) % 4
        return np.choose(phase, [0.0, self.step_m, 0.0, -self.step_m])


@dataclass(frozen=True)
class LoopRecord:
    """A recorded closed-loop experiment (what ``ema.loop/1`` carries) and its truth.

    Attributes
    ----------
    demand : ndarray
        Applied current demand [A].
    x : ndarray
        Measured position [m].
    x_ref : ndarray
        Position demand [m].
    rate_hz : float
        Sample rate [Hz].
    force_per_unit : float
        ``Kt 2 pi N / lead`` [N/A] of the plant.
    truth : dict
        The true load parameters (`actuator.identification.ema_load_parameters`).
    """

    demand: Array
    x: Array
    x_ref: Array
    rate_hz: float
    force_per_unit: float
    truth: dict[str, float]


def run_loop_experiment(
    plant: PhysicalParams = REFERENCE,
    *,
    experiment: LoopExperiment | None = None,
    seed: int = 0,
    noise: SensorNoise | None = None,
    coulomb_nm: float = 0.0,
    nameplate: PhysicalParams = REFERENCE,
    constants: Constants = REFERENCE_CONSTANTS,
    limits: DriveLimits = REFERENCE_LIMITS,
    current_loop_hz: float | None = 500.0,
    current_loop_substeps: int = 10,
) -> LoopRecord:
    """Run the experiment in simulated time and return its record.

    Parameters
    ----------
    plant : PhysicalParams
        True plant [SI].
    experiment : LoopExperiment, optional
        Steps, injected noise and loop specification.
    seed : int
        Seeds the injected noise and the sensor noise.
    noise : SensorNoise, optional
        Sensor noise (default: that of the reference: 0.05 A, 1 rad/s, 1 um).
    coulomb_nm : float
        Coulomb friction torque at the motor [N m].
    nameplate : PhysicalParams
        The model the PIP gains and the drive's current loop are designed for.
    constants, limits
        Gear ratio and lead; drive limits.
    current_loop_hz : float or None
        Bandwidth of the drive's current loop [Hz]; None: an ideal current loop (the current is
        the demand, held over the sample: the paper's assumption, exactly).
    current_loop_substeps : int
        Its updates per control period (a faster loop needs more: below a quarter of its rate).
    """
    e = experiment or LoopExperiment()
    n = max(1, round(e.duration_s * e.rate_hz))
    seeds = np.random.SeedSequence(seed).generate_state(2)
    injected = band_limited_noise(n, e.rate_hz, e.noise_bandwidth_hz, e.noise_rms_a, int(seeds[0]))
    pip = PipController(
        design_pip(
            nameplate,
            dt=1.0 / e.rate_hz,
            wn_hz=e.wn_hz,
            zeta=e.zeta,
            constants=constants,
            current_limit_a=limits.current_limit_a,
        )
    )
    t = np.arange(n) / e.rate_hz
    x_ref = e.position_demand(t)
    sensors = noise or SensorNoise()
    if current_loop_hz is None:
        demand, x = _ideal_loop(
            e, plant, constants, limits, e.rate_hz, coulomb_nm, sensors, pip, x_ref, injected, seeds
        )
    else:
        drive = Drive(
            plant,
            rate_hz=e.rate_hz,
            constants=constants,
            limits=limits,
            nameplate=nameplate,
            current_loop=CurrentLoop(bandwidth_hz=current_loop_hz, substeps=current_loop_substeps),
            coulomb_nm=coulomb_nm,
            noise=sensors,
            seed=int(seeds[1]),
        )
        demand = np.empty(n)
        x = np.empty(n)
        limit = limits.current_limit_a
        for k in range(n):
            reading = drive.read()
            x_d = float(x_ref[k])
            u = pip.step(reading.w, reading.x, x_d) + e.injection(float(injected[k]), reading.x, x_d)
            u = min(max(u, -limit), limit)  # what the drive applies
            demand[k] = u
            x[k] = reading.x
            drive.step(u)
    truth = ema_load_parameters(
        plant.J, plant.D, plant.Kt, constants.gear_ratio, constants.screw_lead_m, coulomb_nm
    )
    force = truth.pop("force_per_unit")
    return LoopRecord(demand, x, x_ref, e.rate_hz, force, truth)


def _ideal_loop(
    experiment: LoopExperiment,
    plant: PhysicalParams,
    constants: Constants,
    limits: DriveLimits,
    rate_hz: float,
    coulomb_nm: float,
    sensors: SensorNoise,
    pip: PipController,
    x_ref: Array,
    injected: Array,
    seeds: Any,
) -> tuple[Array, Array]:
    """The loop with an ideal current loop: exact ZOH of ``J w' = Kt I - D w - Tc sign(w)``.

    A stopped shaft stays stopped while the motor torque is within the Coulomb torque, and the
    friction cannot reverse the motion within a sample (it stops at zero instead), as in
    `actuator.model.drive.Drive`.
    """
    n = x_ref.size
    dt = 1.0 / rate_hz
    lam = plant.D / plant.J
    a = math.exp(-lam * dt)
    k1 = (1.0 - a) / lam
    k2 = (dt - k1) / lam
    r = constants.position_per_rad
    rng = np.random.default_rng(int(seeds[1]))
    noise_w = sensors.w * rng.standard_normal(n)
    noise_x = sensors.x * rng.standard_normal(n)
    demand = np.empty(n)
    xs = np.empty(n)
    w = 0.0
    pos = 0.0
    limit = limits.current_limit_a
    tc = coulomb_nm
    for k in range(n):
        x_meas = pos + float(noise_x[k])
        x_d = float(x_ref[k])
        u = pip.step(w + float(noise_w[k]), x_meas, x_d) + experiment.injection(
            float(injected[k]), x_meas, x_d
        )
        u = min(max(u, -limit), limit)
        demand[k] = u
        xs[k] = x_meas
        torque = plant.Kt * u
        if tc == 0.0:
            pos += r * (k1 * w + k2 * torque / plant.J)
            w = a * w + k1 * torque / plant.J
            continue
        if w == 0.0 and abs(torque) <= tc:
            continue  # stuck
        direction = (1.0 if w > 0.0 else -1.0) if w != 0.0 else (1.0 if torque > 0.0 else -1.0)
        acc = (torque - tc * direction) / plant.J
        w_new = a * w + k1 * acc
        pos += r * (k1 * w + k2 * acc)
        if w_new * direction < 0.0:
            w_new = 0.0
        w = w_new
    return demand, xs


def effective_load_parameters(
    plant: PhysicalParams,
    *,
    nameplate: PhysicalParams = REFERENCE,
    constants: Constants = REFERENCE_CONSTANTS,
    coulomb_nm: float = 0.0,
    current_loop_hz: float = 500.0,
) -> dict[str, float]:
    """The load parameters the position loop sees through the drive's PI current loop.

    The identification assumes the current equals its demand. With the drive's PI
    ``v = (Kp + Ki / s)(I_d - I)`` (``Ki = R_nameplate w_c``), to first order in ``s / w_c``::

        I = I_d (1 - s R / Ki) - (Ke / Ki) s w

    so the back-emf leaks through the current loop as an extra inertia ``Kt Ke / Ki`` and its lag
    ``R / Ki`` turns the viscous friction into inertia ``D R / Ki``: the control model's mass is
    ``(J + Kt Ke / Ki + D R / Ki) r^2`` (0.9 % above ``J r^2`` for the reference at 500 Hz), the
    other parameters are those of `ema_load_parameters`. This is the oracle of the simulator study.

    Returns
    -------
    dict
        ``mass_kg``, ``viscous_Ns_per_m``, ``coulomb_N``, ``offset_N`` [SI].
    """
    ki = nameplate.R * 2.0 * math.pi * current_loop_hz
    j_eff = plant.J + plant.Kt * plant.Ke / ki + plant.D * plant.R / ki
    out = ema_load_parameters(
        j_eff, plant.D, plant.Kt, constants.gear_ratio, constants.screw_lead_m, coulomb_nm
    )
    out.pop("force_per_unit")
    return out

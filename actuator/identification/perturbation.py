"""The perturbation test: its design (signal, amplitude, bandwidth, offset) and a simulated run.

The default design is band-limited white noise of 2 V RMS and 100 Hz bandwidth on a 2 V DC
offset. The offset keeps the motor turning one way, which (measured in `bench/estimation.py`)
makes the friction estimate about five times more precise than zero-mean noise, and turns Coulomb
friction into a constant torque opposing the motion instead of a sign-changing disturbance: the
analysis then estimates it (`actuator.identification.refine.friction_score`) and reports D as the equivalent
viscous friction at the test's mean speed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from actuator.identification.signals import band_limited_noise, prbs
from actuator.model.params import (
    REFERENCE_CONSTANTS,
    REFERENCE_LIMITS,
    Constants,
    DriveLimits,
    PhysicalParams,
)
from actuator.model.simulate import Quantisation, SensorNoise, Trajectory, simulate

__all__ = ["PerturbationDesign", "run_test", "split_seed"]


@dataclass(frozen=True)
class PerturbationDesign:
    """How the test excites the actuator.

    Parameters
    ----------
    signal : {"noise", "prbs"}
        Band-limited white noise or a pseudo-random binary sequence.
    amplitude_v : float
        RMS of the noise, or half the peak-to-peak of the PRBS [V].
    bandwidth_hz : float
        Noise bandwidth; for the PRBS the bit rate is twice this [Hz].
    offset_v : float
        DC offset [V] (0 for a zero-mean test).
    """

    signal: Literal["noise", "prbs"] = "noise"
    amplitude_v: float = 2.0
    bandwidth_hz: float = 100.0
    offset_v: float = 2.0

    def input(self, n: int, rate_hz: float, seed: int) -> np.ndarray:
        """The amplifier input sequence [V], shape (n,)."""
        if self.signal == "prbs":
            divider = max(1, round(rate_hz / (2.0 * self.bandwidth_hz)))
            return prbs(n, self.amplitude_v, seed, clock_divider=divider, offset=self.offset_v)
        return band_limited_noise(n, rate_hz, self.bandwidth_hz, self.amplitude_v, seed, offset=self.offset_v)


def split_seed(seed: int) -> tuple[int, int]:
    """Two independent seeds (excitation, sensor noise) from one user seed."""
    children = np.random.SeedSequence(seed).spawn(2)
    return int(children[0].generate_state(1)[0]), int(children[1].generate_state(1)[0])


def run_test(
    p: PhysicalParams,
    *,
    duration_s: float = 4.0,
    rate_hz: float = 1000.0,
    seed: int = 0,
    design: PerturbationDesign | None = None,
    noise: SensorNoise | None = None,
    quantisation: Quantisation | None = None,
    coulomb_nm: float = 0.0,
    constants: Constants = REFERENCE_CONSTANTS,
    limits: DriveLimits = REFERENCE_LIMITS,
    jitter_s: float = 0.0,
) -> Trajectory:
    """Simulate one perturbation test from rest.

    Parameters
    ----------
    p : PhysicalParams
        True plant [SI].
    duration_s : float
        Test length [s].
    rate_hz : float
        Sample rate [Hz].
    seed : int
        One seed for both the excitation and the sensor noise (split by `split_seed`).
    design : PerturbationDesign, optional
        The excitation (default: `PerturbationDesign()`).
    noise : SensorNoise, optional
        Sensor noise (default: the reference noise of docs/model.md).
    quantisation : Quantisation, optional
        ADC resolution (default: none).
    coulomb_nm : float
        Coulomb friction [N m].
    constants, limits
        Actuator constants and drive limits.
    jitter_s : float
        Timing jitter of the sensors' sampling [s] (see `actuator.model.simulate.simulate`).
    """
    design = design or PerturbationDesign()
    n = round(duration_s * rate_hz)
    excitation_seed, noise_seed = split_seed(seed)
    u = design.input(n, rate_hz, excitation_seed)
    return simulate(
        p,
        u,
        rate_hz,
        constants=constants,
        limits=limits,
        coulomb_nm=coulomb_nm,
        noise=SensorNoise() if noise is None else noise,
        quantisation=quantisation,
        seed=noise_seed,
        jitter_s=jitter_s,
    )

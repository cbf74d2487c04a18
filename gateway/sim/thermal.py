"""The thermal side of a simulated actuator's story: an ambient daily cycle and self-heating at work.

A unit in service is cold in the morning and hot after its working hours. The winding temperature
at an age ``t`` [days] is

    T(t) = mean + amplitude cos(2 pi (t - t_warmest) / period) + rise(t)

where ``rise`` is first-order self-heating: during the working hours of each day it approaches
``work_rise_k`` with time constant ``tau_h``, after them it decays with the same constant. The
node's true parameters at a test are its story's 20 C parameters through the law of
`actuator.model.thermal` with the unit's coefficients; its temperature frame reports ``T`` with
a sensor error (seeded) in the DBC's 0.1 K steps. A node without a `ThermalEnvironment` has no
sensor and sends no temperature: its records are as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from actuator.model.params import PhysicalParams
from actuator.model.thermal import TEMPERATURE_RANGE_C, Thermal, at_temperature

__all__ = ["ThermalEnvironment", "parse_thermal"]


@dataclass(frozen=True)
class ThermalEnvironment:
    """Ambient cycle and self-heating of one unit, and its temperature sensor.

    Parameters
    ----------
    mean_c : float
        Daily mean ambient [C].
    amplitude_k : float
        Half the daily ambient swing [K].
    warmest_hour : float
        Hour of the day of the warmest ambient [h].
    work_hours : tuple of float
        Start and end of the working hours [h of the day].
    work_rise_k : float
        Self-heating the winding approaches at work [K].
    tau_h : float
        Thermal time constant of the winding [h].
    period_days : float
        Length of the cycle [days].
    sensor_std_k : float
        Standard deviation of the sensor's error [K].
    coefficients : Thermal
        The unit's true temperature coefficients.
    """

    mean_c: float = 10.0
    amplitude_k: float = 20.0
    warmest_hour: float = 15.0
    work_hours: tuple[float, float] = (8.0, 17.0)
    work_rise_k: float = 30.0
    tau_h: float = 1.5
    period_days: float = 1.0
    sensor_std_k: float = 0.3
    coefficients: Thermal = field(default_factory=Thermal)

    def ambient_c(self, age_days: float) -> float:
        """Ambient temperature at ``age_days`` [C]."""
        phase = age_days / self.period_days - self.warmest_hour / 24.0
        return self.mean_c + self.amplitude_k * math.cos(2.0 * math.pi * phase)

    def rise_k(self, age_days: float) -> float:
        """Self-heating of the winding above ambient at ``age_days`` [K]."""
        hours_per_day = 24.0 * self.period_days
        h = (age_days * 24.0) % hours_per_day
        start, end = self.work_hours
        worked = end - start
        at_end = self.work_rise_k * (1.0 - math.exp(-worked / self.tau_h))
        if start <= h < end:
            return self.work_rise_k * (1.0 - math.exp(-(h - start) / self.tau_h))
        since_end = h - end if h >= end else h + hours_per_day - end
        return at_end * math.exp(-since_end / self.tau_h)

    def winding_c(self, age_days: float) -> float:
        """True winding temperature [C], within the record's range."""
        lo, hi = TEMPERATURE_RANGE_C
        return min(hi, max(lo, self.ambient_c(age_days) + self.rise_k(age_days)))

    def reading_c(self, age_days: float, rng: np.random.Generator) -> float:
        """What the sensor reports [C]: the truth plus its error, in the DBC's 0.1 K steps."""
        lo, hi = TEMPERATURE_RANGE_C
        t = self.winding_c(age_days) + self.sensor_std_k * float(rng.standard_normal())
        return round(min(hi, max(lo, t)), 1)

    def params_at(self, p20: PhysicalParams, age_days: float) -> PhysicalParams:
        """The unit's true parameters at its winding temperature, from its 20 C parameters."""
        return PhysicalParams(**at_temperature(p20.as_dict(), self.winding_c(age_days), self.coefficients))


def parse_thermal(text: str) -> ThermalEnvironment | None:
    """``none``, ``day`` (the defaults) or ``day:MEAN:AMPLITUDE:RISE`` [C, K, K].

    Raises
    ------
    ValueError
        One line, for an unknown name or a bad number.
    """
    name, *nums = text.strip().lower().split(":")
    if name == "none" and not nums:
        return None
    if name == "day" and len(nums) in (0, 3):
        try:
            values = [float(n) for n in nums]
        except ValueError:
            raise ValueError(f"thermal {text!r}: the numbers after ':' must be numbers") from None
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"thermal {text!r}: the numbers after ':' must be finite numbers")
        if not values:
            return ThermalEnvironment()
        mean, amp, rise = values
        return ThermalEnvironment(mean_c=mean, amplitude_k=amp, work_rise_k=rise)
    raise ValueError(f"thermal {text!r}: use none, day or day:MEAN_C:AMPLITUDE_K:WORK_RISE_K")

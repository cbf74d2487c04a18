"""Raw CiA 402 object values to SI units, from the drive's own factor objects.

| quantity | object | unit on the bus | SI |
|---|---|---|---|
| position | 0x6064 | feed units (0x6092 feed per shaft revolution) | m at the screw |
| velocity | 0x606C | feed units per second | rad/s at the motor |
| current | 0x6078 | per mille of the motor rated current 0x6075 (mA) | A |
| torque | 0x6071, 0x6074, 0x6077 | per mille of the motor rated torque 0x6076 (mN m) | N m |
| DC link | 0x6079 | mV | V |
| voltage | vendor objects | the vendor table's ``volts_per_unit`` | V |

The gear ratio is 0x6091 (motor revolutions per shaft revolution), the screw lead 0x6092 (feed per
shaft revolution, times the vendor's ``feed_unit_m``), the torque constant the rated torque over
the rated current (0x6076 / 0x6075), the current limit 0x6073 (per mille of the rated current).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Scaling"]


@dataclass(frozen=True)
class Scaling:
    """The conversion factors of one drive.

    Parameters
    ----------
    gear_motor_revs, gear_shaft_revs : int
        0x6091 sub 1 and sub 2.
    feed, feed_shaft_revs : int
        0x6092 sub 1 and sub 2 [feed units, revolutions].
    feed_unit_m : float
        Metres per feed unit (the vendor table).
    rated_current_ma : int
        0x6075 [mA].
    rated_torque_mnm : int or None
        0x6076 [mN m], when the drive has it.
    max_current_permille : int
        0x6073 [per mille of the rated current].
    volts_per_unit : float
        Volts per unit of the vendor's voltage objects.
    """

    gear_motor_revs: int
    gear_shaft_revs: int
    feed: int
    feed_shaft_revs: int
    feed_unit_m: float
    rated_current_ma: int
    rated_torque_mnm: int | None
    max_current_permille: int
    volts_per_unit: float = 1e-3

    def problems(self) -> list[str]:
        """What makes these factors unusable (a zero divisor), in plain words; empty when fine."""
        out = []
        for name, value, obj in (
            ("gear ratio motor revolutions", self.gear_motor_revs, "0x6091 sub 1"),
            ("gear ratio shaft revolutions", self.gear_shaft_revs, "0x6091 sub 2"),
            ("feed", self.feed, "0x6092 sub 1"),
            ("feed shaft revolutions", self.feed_shaft_revs, "0x6092 sub 2"),
            ("motor rated current", self.rated_current_ma, "0x6075"),
            ("max current", self.max_current_permille, "0x6073"),
        ):
            if value <= 0:
                out.append(f"{name} ({obj}) is {value}: it must be above 0")
        return out

    @property
    def gear_ratio(self) -> float:
        """Motor revolutions per screw revolution."""
        return self.gear_motor_revs / self.gear_shaft_revs

    @property
    def screw_lead_m(self) -> float:
        """Screw travel per screw revolution [m]."""
        return self.feed * self.feed_unit_m / self.feed_shaft_revs

    @property
    def rated_current_a(self) -> float:
        """Motor rated current [A]."""
        return self.rated_current_ma * 1e-3

    @property
    def current_limit_a(self) -> float:
        """The drive's current limit [A] (0x6073 of the rated current)."""
        return self.max_current_permille * 1e-3 * self.rated_current_a

    @property
    def torque_constant(self) -> float | None:
        """Kt [N m/A], the rated torque over the rated current; None without 0x6076."""
        if not self.rated_torque_mnm:
            return None
        return self.rated_torque_mnm * 1e-3 / self.rated_current_a

    def position_m(self, raw: int) -> float:
        """0x6064 [feed units] to metres at the screw."""
        return raw * self.feed_unit_m

    def speed_rad_s(self, raw: int) -> float:
        """0x606C [feed units/s] to rad/s at the motor."""
        return raw * self.feed_unit_m / self.screw_lead_m * self.gear_ratio * 2.0 * math.pi

    def current_a(self, raw: int) -> float:
        """0x6078 [per mille of rated current] to amperes."""
        return raw * 1e-3 * self.rated_current_a

    def torque_to_current_a(self, raw: int) -> float:
        """A torque object [per mille of rated torque] as the current it asks for [A]."""
        return raw * 1e-3 * self.rated_current_a

    def current_to_torque_raw(self, amps: float) -> int:
        """A current demand [A] as target torque 0x6071 [per mille of rated torque], rounded."""
        return round(1e3 * amps / self.rated_current_a)

    def volts(self, raw: int) -> float:
        """A vendor voltage object to volts."""
        return raw * self.volts_per_unit

    def volts_raw(self, volts: float) -> int:
        """Volts as the vendor's voltage demand, rounded to its step."""
        return round(volts / self.volts_per_unit)

    @staticmethod
    def dc_link_v(raw: int) -> float:
        """0x6079 [mV] to volts."""
        return raw * 1e-3

    def position_raw(self, metres: float) -> int:
        """Metres at the screw as 0x6064 (for the simulated drive)."""
        return round(metres / self.feed_unit_m)

    def speed_raw(self, rad_s: float) -> int:
        """rad/s at the motor as 0x606C (for the simulated drive)."""
        return round(rad_s / (2.0 * math.pi) / self.gear_ratio * self.screw_lead_m / self.feed_unit_m)

    def current_raw(self, amps: float) -> int:
        """Amperes as 0x6078 (for the simulated drive)."""
        return round(1e3 * amps / self.rated_current_a)

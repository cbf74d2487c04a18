"""Physical parameters and known constants of an electro-mechanical actuator.

The symbols follow the paper (and `contract.vocabulary`): R [ohm], L [H], D [N m s/rad], J [kg m^2],
Kt [N m/A], Ke [V s/rad]; the known constants are the amplifier gain Ag [V/V], the gear ratio
N [motor revolutions per screw revolution] and the screw lead [m].
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from contract.vocabulary import PARAMETER_NAMES, PARAMETER_UNITS

__all__ = [
    "PARAMETER_NAMES",
    "PARAMETER_UNITS",
    "REFERENCE",
    "REFERENCE_CONSTANTS",
    "REFERENCE_LIMITS",
    "Constants",
    "DriveLimits",
    "PhysicalParams",
]


@dataclass(frozen=True)
class PhysicalParams:
    """The six physical parameters of the motor-gearbox-ballscrew drive, in SI units.

    Parameters
    ----------
    R : float
        Winding resistance [ohm].
    L : float
        Winding inductance [H].
    D : float
        Viscous friction referred to the motor shaft [N m s/rad].
    J : float
        Inertia referred to the motor shaft [kg m^2].
    Kt : float
        Torque constant [N m/A].
    Ke : float
        Back-emf constant [V s/rad].
    """

    R: float
    L: float
    D: float
    J: float
    Kt: float
    Ke: float

    def as_dict(self) -> dict[str, float]:
        """Return the parameters as ``{symbol: value}`` in the order of `PARAMETER_NAMES`."""
        return {"R": self.R, "L": self.L, "D": self.D, "J": self.J, "Kt": self.Kt, "Ke": self.Ke}

    def as_array(self) -> list[float]:
        """The parameters as a list in the order of `PARAMETER_NAMES`."""
        return [self.R, self.L, self.D, self.J, self.Kt, self.Ke]

    def scaled(self, **factors: float) -> PhysicalParams:
        """Return a copy with some parameters multiplied, e.g. ``p.scaled(D=1.2)``.

        Raises
        ------
        ValueError
            If a factor names an unknown parameter.
        """
        unknown = set(factors) - set(PARAMETER_NAMES)
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)}; known: {', '.join(PARAMETER_NAMES)}")
        return replace(self, **{k: getattr(self, k) * f for k, f in factors.items()})

    def with_values(self, **values: float) -> PhysicalParams:
        """Return a copy with some parameters replaced by absolute values [SI]."""
        unknown = set(values) - set(PARAMETER_NAMES)
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)}; known: {', '.join(PARAMETER_NAMES)}")
        return replace(self, **values)


@dataclass(frozen=True)
class Constants:
    """Known, non-ageing constants of an actuator.

    Parameters
    ----------
    amplifier_gain : float
        Ag, motor voltage per unit of amplifier input [V/V].
    gear_ratio : float
        N, motor revolutions per ballscrew revolution [-].
    screw_lead_m : float
        Ballscrew lead, travel per screw revolution [m].
    """

    amplifier_gain: float = 1.0
    gear_ratio: float = 10.0
    screw_lead_m: float = 0.005

    @property
    def position_per_rad(self) -> float:
        """Ballscrew travel per radian of motor shaft [m/rad]: lead / (2 pi N)."""
        import math

        return self.screw_lead_m / (2.0 * math.pi * self.gear_ratio)


@dataclass(frozen=True)
class DriveLimits:
    """Limits of the drive electronics.

    Parameters
    ----------
    supply_v : float
        Supply voltage: the motor voltage is clipped to +/- this [V].
    current_limit_a : float
        Current limit of the drive [A]; the drive clamps the winding current to +/- this.
    """

    supply_v: float = 24.0
    current_limit_a: float = 10.0


REFERENCE = PhysicalParams(R=1.0, L=1.25e-3, D=3.0e-4, J=1.0e-4, Kt=0.05, Ke=0.05)
"""The lab-scale reference actuator (docs/model.md)."""

REFERENCE_CONSTANTS = Constants(amplifier_gain=1.0, gear_ratio=10.0, screw_lead_m=0.005)
REFERENCE_LIMITS = DriveLimits(supply_v=24.0, current_limit_a=10.0)

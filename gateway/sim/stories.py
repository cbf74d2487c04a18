"""Health stories of simulated actuators: how the true parameters change with age.

A story maps the node's age [days] to its true `PhysicalParams`. The faults are those the
condition monitoring is built to see (paper, section 7): friction rising (D) and the winding
degrading (R and L rising together: +13 % R and +20 % L is the paper's winding fault).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from actuator.model.params import REFERENCE, PhysicalParams

__all__ = ["FrictionGrowth", "HealthStory", "Healthy", "WindingDegradation", "parse_story"]


class HealthStory(Protocol):
    """True parameters as a function of age."""

    def params_at(self, age_days: float) -> PhysicalParams:
        """The true parameters at ``age_days`` [days]."""
        ...

    def describe(self) -> str:
        """One line in plain words."""
        ...


@dataclass(frozen=True)
class Healthy:
    """A unit whose parameters never change."""

    base: PhysicalParams = REFERENCE

    def params_at(self, age_days: float) -> PhysicalParams:
        """Always ``base``."""
        return self.base

    def describe(self) -> str:
        """``healthy``."""
        return "healthy"


@dataclass(frozen=True)
class FrictionGrowth:
    """Viscous friction growing linearly: ``D(t) = D0 (1 + percent_per_day t / 100)``, from ``onset_days``.

    Parameters
    ----------
    base : PhysicalParams
        Parameters when new.
    percent_per_day : float
        Growth of D [% of D0 per day].
    onset_days : float
        Age at which the growth starts [days].
    """

    base: PhysicalParams = REFERENCE
    percent_per_day: float = 2.0
    onset_days: float = 0.0

    def params_at(self, age_days: float) -> PhysicalParams:
        """D grown by the days since onset."""
        days = max(0.0, age_days - self.onset_days)
        return self.base.scaled(D=1.0 + self.percent_per_day * days / 100.0)

    def describe(self) -> str:
        """E.g. ``friction +2 %/day``."""
        return f"friction +{self.percent_per_day:g} %/day from day {self.onset_days:g}"


@dataclass(frozen=True)
class WindingDegradation:
    """Winding resistance and inductance rising linearly with age (insulation breakdown, heating).

    Parameters
    ----------
    base : PhysicalParams
        Parameters when new.
    r_percent_per_day, l_percent_per_day : float
        Growth of R and of L [% per day]; the defaults reach the paper's fault (+13 % R, +20 % L)
        in ten days.
    onset_days : float
        Age at which the degradation starts [days].
    """

    base: PhysicalParams = REFERENCE
    r_percent_per_day: float = 1.3
    l_percent_per_day: float = 2.0
    onset_days: float = 0.0

    def params_at(self, age_days: float) -> PhysicalParams:
        """R and L grown by the days since onset."""
        days = max(0.0, age_days - self.onset_days)
        return self.base.scaled(
            R=1.0 + self.r_percent_per_day * days / 100.0, L=1.0 + self.l_percent_per_day * days / 100.0
        )

    def describe(self) -> str:
        """E.g. ``winding R +1.3 %/day, L +2 %/day``."""
        return (
            f"winding R +{self.r_percent_per_day:g} %/day, L +{self.l_percent_per_day:g} %/day "
            f"from day {self.onset_days:g}"
        )


def parse_story(text: str, base: PhysicalParams = REFERENCE) -> HealthStory:
    """``healthy``, ``friction[:PCT_PER_DAY]`` or ``winding[:R_PCT:L_PCT]`` as a story.

    Raises
    ------
    ValueError
        With a one-line message for an unknown name or a bad number.
    """
    name, *nums = text.strip().lower().split(":")
    try:
        values = [float(n) for n in nums]
    except ValueError:
        raise ValueError(f"story {text!r}: the numbers after ':' must be numbers") from None
    if name == "healthy" and not values:
        return Healthy(base)
    if name == "friction" and len(values) <= 1:
        return FrictionGrowth(base, *values)
    if name == "winding" and len(values) in (0, 2):
        return WindingDegradation(base, *values)
    raise ValueError(f"story {text!r}: use healthy, friction[:PCT_PER_DAY] or winding[:R_PCT:L_PCT]")

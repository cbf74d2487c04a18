"""Limits the contracts share: the detector settings' ranges, threshold and id bounds, years.

>>> SETTING_RANGES["cusum_h"]
(0.0, 50.0, False)
"""

from __future__ import annotations

__all__ = [
    "ALPHA_COPPER",
    "BETA_NDFEB",
    "COEFFICIENT_RANGES",
    "INT32_MAX",
    "PCT_MAX",
    "SETTING_RANGES",
    "TEMPERATURE_RANGE_C",
    "YEARS",
]

PCT_MAX = 1000.0
"""Largest watch or alarm threshold [%]: a tenfold change is a fault whatever the parameter."""

SETTING_RANGES: dict[str, tuple[float, float, bool]] = {
    "n_baseline": (1, 100, True),
    "cusum_k": (0.0, 10.0, True),
    "cusum_h": (0.0, 50.0, False),
    "trend_window": (3, 1000, True),
    "trend_min_tests": (3, 1000, True),
    "trend_confidence": (0.5, 0.9999, True),
}
"""Setting -> (lowest, highest, whether the lowest is allowed) of the detector settings.

Beyond them a setting silently stops the assessment from working: a decision interval of 1e308
standard uncertainties never signals, a baseline of a million tests never forms, a confidence of
1 - 1e-12 never projects. The CUSUM's average run length at h = 50 is already astronomically long.
"""

INT32_MAX = 2**31 - 1
"""Largest row id and offset: ids are 32-bit integers on PostgreSQL."""

YEARS = (1970, 2099)
"""The years a time may have (in its own timezone), so that it is a real test's time in any zone."""

TEMPERATURE_RANGE_C = (-60.0, 200.0)
"""Temperatures a record may carry [C]: below -60 C no drive runs, above 200 C no winding insulation
(class H is 180 C) survives."""

ALPHA_COPPER = 0.00393
"""Temperature coefficient of copper resistance at 20 C [1/K]."""

BETA_NDFEB = -0.0012
"""Reversible temperature coefficient of a sintered NdFeB magnet's flux [1/K]."""

COEFFICIENT_RANGES: dict[str, tuple[float, float]] = {
    "alpha_R": (0.002, 0.006),
    "beta_K": (-0.004, 0.0),
}
"""Physical ranges of an actuator's temperature coefficients [1/K]. alpha_R: aluminium
0.0039-0.0043, copper 0.00393, brass and alloyed windings down to ~0.002, nickel ~0.006. beta_K:
ferrite -0.002, NdFeB -0.0008 to -0.0013, SmCo -0.0003 to -0.0004, bonded magnets and the flux of
the whole circuit up to ~-0.004; a magnet does not gain flux with heat."""

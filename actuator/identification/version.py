"""The analysis method's version and the settings it runs with, stored beside every result.

`ANALYSIS_VERSION` is bumped whenever a change of the method can change a stored result
(parameters, std, acceptance), so that a trend never silently mixes two methods and
``ema reanalyze`` knows which stored tests are behind.

Versions:

- ``"1"``: every analysis stored before results were versioned (the settings were not kept).
- ``"2"``: SRIV, exact inverse ZOH, algebraic transform and ML refinement with the sandwich
  covariance, Coulomb friction by score test, temperature referral to 20 C; the acceptance
  thresholds are those of `analysis_settings`.
- ``"3"``: the refinement's Jacobian of the ZOH map is right for an underdamped actuator
  (complex continuous poles); it was wrong by up to its own size there, which cost iterations and
  overstated some std by tens of percent. Overdamped actuators give the numbers of ``"2"``.
- ``"4"``: the same Jacobian is right near repeated poles too (continuous poles within 0.1 % of
  their size of each other, a nearly critically damped actuator): there the closed-form ZOH's
  complex-step derivatives had lost up to a few percent, so the refinement took more steps
  and its std were off by as much; it now takes the general matrix exponential. Every other
  actuator gives the numbers of ``"3"`` (to 1e-8: the estimators' passes are compiled since).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from actuator.identification.acceptance import AcceptanceConfig

__all__ = ["ANALYSIS_VERSION", "LEGACY_VERSION", "analysis_settings"]

ANALYSIS_VERSION = "4"
"""The version of the method `actuator.identification.analysis.analyze` implements."""

LEGACY_VERSION = "1"
"""The version of results stored before versioning."""


def analysis_settings(config: AcceptanceConfig | None = None) -> dict[str, Any]:
    """The settings a result was computed with: the acceptance thresholds and estimator options.

    Parameters
    ----------
    config : AcceptanceConfig, optional
        The acceptance thresholds used (the defaults when None).

    Returns
    -------
    dict
        JSON-ready: ``{"acceptance": {...}, "sriv_tol": .., "refine_tol": ..}``; the
        tolerances are dimensionless (relative parameter change, chi-square decrease).
    """
    return {
        "acceptance": asdict(config or AcceptanceConfig()),
        "sriv_tol": 1e-5,
        "refine_tol": 1e-4,
    }

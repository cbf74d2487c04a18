"""Mechanical-only identification from a current-driven test (a drive in cyclic synchronous torque).

When the drive closes its own current loop and the test perturbs the current demand, the winding
voltage is neither applied nor measured: R, L and Ke do not enter the data and cannot be
estimated. What the data do determine is the mechanics at the motor shaft::

    J dw/dt = Kt i_demand - D w - Tc sign(w) - T0

(the current loop taken as fast against the mechanics: its bandwidth is hundreds of hertz, the
mechanical pole D/J a few). With Kt known (the drive's rated torque over its rated current,
CiA 402 objects 0x6076 / 0x6075) this is the load model of `actuator.identification.closed_loop`
at the motor shaft, so the same refined-IV estimator (consistent, with standard deviations) is
used on the demand and the position, and its load-side results are referred to the motor:
``J = M / r^2``, ``D = Fv / r^2``, ``Tc = Fc / r``, ``T0 = F0 / r`` with ``r = 2 pi N / lead``.

The result has the analysis-result shape: ``parameters`` ``J``, ``D``, ``Kt`` (the known value,
std 0), ``coulomb_Nm`` and ``offset_Nm``; ``not_identified`` gives for ``R``, ``L`` and ``Ke`` the
reason instead of a number.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from actuator.identification.analysis import AnalysisResult
from actuator.identification.closed_loop import identify_loop
from actuator.identification.closed_loop_acceptance import LoopAcceptance

__all__ = ["NOT_IDENTIFIABLE", "analyze_current_driven"]

NOT_IDENTIFIABLE = {
    "R": "not identifiable from a current-driven test: the drive's current loop hides the winding "
    "voltage (test the drive in a voltage mode for R)",
    "L": "not identifiable from a current-driven test: the drive's current loop hides the winding "
    "voltage (test the drive in a voltage mode for L)",
    "Ke": "not identifiable from a current-driven test: the back-emf acts on the voltage, which the "
    "drive's current loop absorbs (test the drive in a voltage mode for Ke)",
}
"""Why a current-driven test gives no R, L or Ke."""

Samples = ArrayLike | Sequence[float | None]


def _as_array(x: Samples) -> NDArray[np.float64]:
    """Samples as floats, JSON null as NaN."""
    if isinstance(x, list):
        x = [math.nan if v is None else v for v in x]
    return np.asarray(x, dtype=np.float64).ravel()


def analyze_current_driven(
    i_demand: Samples,
    x: Samples | None,
    rate_hz: float | None,
    *,
    kt: float | None,
    gear_ratio: float,
    screw_lead_m: float,
    config: LoopAcceptance | None = None,
) -> AnalysisResult:
    """Estimate J, D and the Coulomb friction from a test that perturbed the current demand.

    Parameters
    ----------
    i_demand : array_like, shape (n,)
        Current demand the drive applied, held over each sample [A].
    x : array_like, shape (n,)
        Measured ballscrew position [m]; None or null samples where lost.
    rate_hz : float or None
        Sample rate [Hz].
    kt : float or None
        Torque constant [N m/A] (the record's ``known.Kt``): it fixes the mechanical scale.
    gear_ratio : float
        Motor revolutions per screw revolution.
    screw_lead_m : float
        Screw lead [m].
    config : LoopAcceptance, optional
        Thresholds of the estimator's acceptance rules.

    Returns
    -------
    AnalysisResult
        ``parameters`` J [kg m^2], D [N m s/rad], Kt [N m/A], coulomb_Nm, offset_Nm [N m] with
        ``std``; ``fit_percent`` ``{"position", "overall"}``; ``not_identified`` R, L, Ke with
        the reason; or refused with ``reasons``.
    """
    out = AnalysisResult(not_identified=dict(NOT_IDENTIFIABLE))
    if kt is None or not kt > 0:
        out.reasons.append(
            "a current-driven test needs the torque constant: give known Kt (the drive's rated "
            "torque 0x6076 over its rated current 0x6075)"
        )
        return out
    if x is None:
        out.reasons.append("a current-driven test needs the position x: the record has none")
        return out
    xs = _as_array(x)
    missing = int(np.isnan(xs).sum())
    if missing:
        # the estimator needs every sample: a short gap is filled by the straight line between
        # its neighbours (a sub-sample of the motion), longer ones refuse the test
        ok = ~np.isnan(xs)
        if missing > 0.01 * xs.size or not ok[0] or not ok[-1]:
            out.reasons.append(f"{missing} position samples are missing: more than 1 % (or at an end)")
            return out
        k = np.arange(xs.size)
        xs[~ok] = np.interp(k[~ok], k[ok], xs[ok])
    r = 2.0 * math.pi * gear_ratio / screw_lead_m
    res = identify_loop(i_demand, xs, rate_hz, kt * r, config=config)
    out.missing_samples = {"position": missing}
    out.diagnostics = {
        "method": "refined IV on the load model (current demand to position)",
        **res.diagnostics,
    }
    if not res.accepted:
        out.reasons = list(res.reasons)
        return out
    p, s = res.parameters, res.std
    out.parameters = {
        "J": p["mass_kg"] / r**2,
        "D": p["viscous_Ns_per_m"] / r**2,
        "Kt": kt,
        "coulomb_Nm": p["coulomb_N"] / r,
        "offset_Nm": p["offset_N"] / r,
    }
    out.std = {
        "J": s["mass_kg"] / r**2,
        "D": s["viscous_Ns_per_m"] / r**2,
        "Kt": 0.0,
        "coulomb_Nm": s["coulomb_N"] / r,
        "offset_Nm": s["offset_N"] / r,
    }
    fit = res.fit_percent.get("position", 0.0)
    out.fit_percent = {"position": fit, "overall": fit}
    out.accepted = True
    return out

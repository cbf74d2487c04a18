"""The design model from a closed-loop identification: the load parameters back at the motor.

The closed-loop test identifies ``M x'' + Fv x' + Fc sign(x') + offset = force_per_unit u`` at the
load (`actuator.identification.closed_loop`). The PIP design model is the motor's
``J w' + D w = Kt I`` with ``w = r v``, ``r = 2 pi N / lead`` [rad/m]: ``J = M / r^2``,
``D = Fv / r^2``, ``Kt = force_per_unit / r``. R, L and Ke do not enter the PIP design and are not
identified in closed loop: they are taken from a base set (the nameplate, or the latest
condition-monitoring estimate).

The std: J and D from those of M and Fv; Kt is fixed by the convention ``force_per_unit = Kt r``
(an error in Kt shows as an error in M), so its std is 0 and the Kt/J uncertainty the observers
allow for (`actuator.control.fdia.model_error_from_estimate`) is that of M alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from actuator.model.params import PARAMETER_NAMES, Constants, PhysicalParams

__all__ = ["motor_parameters_from_load"]


def motor_parameters_from_load(
    load: Mapping[str, float],
    load_std: Mapping[str, float],
    force_per_unit: float,
    constants: Constants,
    base: PhysicalParams,
) -> tuple[dict[str, float], dict[str, float]]:
    """The six parameters and their std [SI] for a design from a closed-loop model.

    Parameters
    ----------
    load, load_std : mapping
        ``mass_kg`` [kg] and ``viscous_Ns_per_m`` [N s/m] (and their std) at the load.
    force_per_unit : float
        Force at the load per ampere of current demand [N/A].
    constants : Constants
        Gear ratio and screw lead of the actuator.
    base : PhysicalParams
        Where R, L and Ke come from.

    Returns
    -------
    parameters, std : dict
        ``{R, L, D, J, Kt, Ke}`` [SI]; the std of R, L and Ke are 0 (not estimated here).

    Raises
    ------
    ValueError
        If a value is missing, not finite or not positive.

    Examples
    --------
    >>> from actuator.model.params import REFERENCE, REFERENCE_CONSTANTS
    >>> p, s = motor_parameters_from_load(
    ...     {"mass_kg": 15791.37, "viscous_Ns_per_m": 47374.1}, {"mass_kg": 1.0, "viscous_Ns_per_m": 5.0},
    ...     628.3185, REFERENCE_CONSTANTS, REFERENCE)
    >>> round(p["J"] * 1e4, 4), round(p["D"] * 1e4, 4), round(p["Kt"], 4)
    (1.0, 3.0, 0.05)
    """
    r = 2.0 * math.pi * constants.gear_ratio / constants.screw_lead_m
    try:
        m, fv = float(load["mass_kg"]), float(load["viscous_Ns_per_m"])
        sm, sfv = float(load_std["mass_kg"]), float(load_std["viscous_Ns_per_m"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"the closed-loop model is incomplete ({exc})") from None
    values = {"mass_kg": m, "viscous_Ns_per_m": fv, "force_per_unit": force_per_unit}
    bad = [f"{k}={v:g}" for k, v in values.items() if not (math.isfinite(v) and v > 0)]
    if bad or not all(math.isfinite(v) and v >= 0 for v in (sm, sfv)):
        raise ValueError(f"the closed-loop model is not physical: {', '.join(bad) or 'a std is negative'}")
    params = {k: float(getattr(base, k)) for k in PARAMETER_NAMES}
    params.update(J=m / r**2, D=fv / r**2, Kt=force_per_unit / r)
    std = dict.fromkeys(PARAMETER_NAMES, 0.0)
    std.update(J=sm / r**2, D=sfv / r**2)
    return params, std

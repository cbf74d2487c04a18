"""The identified model's current and speed for a stored test (for plots against the data)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from actuator.model.params import PhysicalParams
from actuator.model.statespace import discrete_tf, electromechanical_ss, zoh

__all__ = ["model_output"]


def model_output(
    parameters: dict[str, float],
    u: NDArray[np.float64],
    rate_hz: float,
    amplifier_gain: float,
    diagnostics: dict[str, Any] | None = None,
) -> NDArray[np.float64]:
    """Current [A] and speed [rad/s] of the model with these parameters, from rest, shape (2, n).

    When the analysis found Coulomb friction, the model carries it (viscous D plus a torque
    opposing the motion), as in the fit.
    """
    coulomb = (diagnostics or {}).get("coulomb")
    p = PhysicalParams(**parameters)
    if not coulomb:
        return discrete_tf(*electromechanical_ss(p, amplifier_gain), 1.0 / rate_hz).simulate(u)
    p = p.with_values(D=float(coulomb["viscous_D"]))
    A, B = electromechanical_ss(p, amplifier_gain)
    B = np.hstack([B, [[0.0], [-1.0 / p.J]]])
    Ad, Bd = zoh(A, B, 1.0 / rate_hz)
    torque = float(coulomb["torque_Nm"])
    x = np.zeros(2)
    out = np.empty((2, u.size))
    for k in range(u.size):  # the friction torque follows the model's own speed
        out[:, k] = x
        x = Ad @ x + Bd @ np.array([u[k], torque * np.clip(x[1] / 3.0, -1.0, 1.0)])
    return out

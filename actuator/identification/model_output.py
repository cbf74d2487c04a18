"""The identified model's current and speed for a test, as the fit computed them (for plots).

The Coulomb friction term of the fit is a torque ``Tc * shape`` opposing the motion, where the
shape is the sign of the speed smoothed over ``COULOMB_SMOOTHING_SIGMAS`` standard deviations of
the speed noise (`coulomb_shape`), taken from the viscous-only model's speed. The analysis stores
the width and that model's parameters in ``diagnostics["coulomb"]``, so that the model output
plotted later is the fitted model's own.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from actuator.model.params import PhysicalParams
from actuator.model.statespace import discrete_tf, electromechanical_ss, zoh

__all__ = ["COULOMB_SMOOTHING_SIGMAS", "coulomb_shape", "model_output"]

Array = NDArray[np.float64]

COULOMB_SMOOTHING_SIGMAS = 3.0
"""Width of the smoothed sign of the speed [speed-noise standard deviations]: below it the
friction torque fades linearly to zero, so noise around standstill does not flip it."""


def coulomb_shape(speed: Array, smoothing_rad_s: float) -> Array:
    """The Coulomb friction torque's shape: ``clip(speed / smoothing, -1, 1)`` [unitless].

    Parameters
    ----------
    speed : ndarray
        Motor speed [rad/s] (the viscous-only model's).
    smoothing_rad_s : float
        Speed at which the shape reaches +-1 [rad/s]: `COULOMB_SMOOTHING_SIGMAS` times the
        speed-noise standard deviation.

    >>> coulomb_shape(np.array([-9.0, -1.5, 0.0, 3.0]), 3.0).tolist()
    [-1.0, -0.5, 0.0, 1.0]
    """
    return np.clip(speed / max(float(smoothing_rad_s), 1e-9), -1.0, 1.0)


def _simulate(p: PhysicalParams, u: Array, rate_hz: float, amplifier_gain: float) -> Array:
    return discrete_tf(*electromechanical_ss(p, amplifier_gain), 1.0 / rate_hz).simulate(u)


def model_output(
    parameters: Mapping[str, float],
    u: Array,
    rate_hz: float,
    amplifier_gain: float,
    diagnostics: Mapping[str, Any] | None = None,
) -> Array:
    """Current [A] and speed [rad/s] of the fitted model, from rest, shape (2, n).

    Parameters
    ----------
    parameters : mapping
        The six physical parameters [SI] of the analysis result.
    u : ndarray
        Voltage demand [V].
    rate_hz : float
        Sample rate [Hz].
    amplifier_gain : float
        Ag [V/V].
    diagnostics : mapping, optional
        The analysis's diagnostics. With a ``coulomb`` entry the model carries the friction
        torque as the fit did (viscous D plus ``torque_Nm`` times `coulomb_shape`). A result
        stored before the entry held ``smoothing_rad_s`` gets the shape from the model's own
        speed with the width of its stored speed noise.
    """
    coulomb = (diagnostics or {}).get("coulomb")
    p = PhysicalParams(**parameters)
    if not coulomb:
        return _simulate(p, u, rate_hz, amplifier_gain)
    viscous = p.with_values(D=float(coulomb["viscous_D"]))
    A, B = electromechanical_ss(viscous, amplifier_gain)
    B = np.hstack([B, [[0.0], [-1.0 / viscous.J]]])
    Ad, Bd = zoh(A, B, 1.0 / rate_hz)
    torque = float(coulomb["torque_Nm"])
    if "smoothing_rad_s" in coulomb and "shape_parameters" in coulomb:
        plain = PhysicalParams(**coulomb["shape_parameters"])
        shape = coulomb_shape(_simulate(plain, u, rate_hz, amplifier_gain)[1], coulomb["smoothing_rad_s"])
        return _run(Ad, Bd, np.vstack([u, torque * shape]))
    noise = float(((diagnostics or {}).get("noise_std") or {}).get("speed", 1.0))
    smoothing = COULOMB_SMOOTHING_SIGMAS * noise
    x = np.zeros(2)
    out = np.empty((2, u.size))
    for k in range(u.size):  # the friction torque follows the model's own speed
        out[:, k] = x
        x = Ad @ x + Bd @ np.array([u[k], torque * float(coulomb_shape(np.array(x[1]), smoothing))])
    return out


def _run(Ad: Array, Bd: Array, inputs: Array) -> Array:
    """Outputs (the two states) of ``x+ = Ad x + Bd v`` from rest: the state before each input."""
    x = np.zeros(Ad.shape[0])
    out = np.empty((Ad.shape[0], inputs.shape[1]))
    for k in range(inputs.shape[1]):
        out[:, k] = x
        x = Ad @ x + Bd @ inputs[:, k]
    return out

"""Acceptance rules of the closed-loop identification: can a record, and then its estimate,
support a control model? Each failed rule is a sentence for the user.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from actuator.identification.closed_loop_model import Array

__all__ = ["LoopAcceptance"]


@dataclass(frozen=True)
class LoopAcceptance:
    """Thresholds of the acceptance rules of `identify_loop`.

    Parameters
    ----------
    min_duration_s : float
        Shortest record [s].
    min_moves : float
        The position must span at least this many times its noise-free resolution (the smallest
        step between samples), else it "never moves".
    min_fit_percent : float
        Lowest R_T^2 (in %) of the simulated position.
    max_relative_std : float
        Largest relative standard deviation of the mass and of the viscous friction.
    noise_order : int
        Order of the autoregressive noise model (0: white noise, plain SRIV).
    max_iter : int
        Upper bound on the refined-IV iterations.
    tol : float
        Convergence: the largest change of ``log alpha, beta, gamma, delta`` in one iteration,
        in units of their standard deviations.
    """

    min_duration_s: float = 1.0
    min_moves: float = 20.0
    min_fit_percent: float = 90.0
    max_relative_std: float = 0.25
    noise_order: int = 0
    max_iter: int = 60
    tol: float = 0.01


# --- acceptance rules -----------------------------------------------------------------------


def _check_raw(u: Array, x: Array, rate_hz: float | None, g: float, cfg: LoopAcceptance) -> list[str]:
    reasons: list[str] = []
    if rate_hz is None:
        reasons.append("the sample rate is missing: set sample_rate_hz (Hz)")
    elif not (np.isfinite(rate_hz) and rate_hz > 0):
        reasons.append(f"the sample rate must be a positive number of Hz, got {rate_hz!r}")
    if not (np.isfinite(g) and g != 0):
        reasons.append(f"axis.force_per_unit must be a finite, non-zero number of N per unit, got {g!r}")
    if u.size != x.size:
        reasons.append(
            f"the signals have unequal lengths (demand: {u.size}, x: {x.size}); "
            "every signal needs one sample per tick"
        )
    for name, s in (("demand", u), ("position x", x)):
        bad = int(np.count_nonzero(~np.isfinite(s)))
        if bad:
            reasons.append(f"{name} has {bad} non-finite sample(s) (NaN, null or infinite)")
    if reasons:
        return reasons
    assert rate_hz is not None
    if u.size / rate_hz < cfg.min_duration_s or u.size < 50:
        return [
            f"the record lasts {u.size / rate_hz:.3g} s; at least {cfg.min_duration_s:g} s is needed "
            "(10 s or more is the usual experiment)"
        ]
    if np.ptp(u) == 0.0 or np.std(u) < 1e-9 * max(1.0, abs(float(np.mean(u)))):
        reasons.append("the demand is constant: no excitation (the experiment needs steps and noise)")
    span = float(np.ptp(x))
    steps = np.abs(np.diff(x))
    resolution = float(np.min(steps[steps > 0])) if np.any(steps > 0) else 0.0
    if span == 0.0 or span < cfg.min_moves * resolution:
        reasons.append(
            f"the position never moves (it spans {span:.3g} m): the axis is blocked, or the "
            "position sensor or its channel is dead"
        )
    return reasons


def _check_estimate(
    parameters: dict[str, float], std: dict[str, float], fit_pct: float, s: Array, cfg: LoopAcceptance
) -> list[str]:
    reasons = []
    if not all(np.isfinite(v) for v in (*parameters.values(), *std.values())):
        return ["the estimate is not finite: the record does not determine the model"]
    if fit_pct < cfg.min_fit_percent:
        reasons.append(
            f"the simulated position fits the measured one with R_T^2 = {fit_pct:.1f} %, below the "
            f"{cfg.min_fit_percent:g} % threshold: the record is not explained by the model"
        )
    moving = s[np.abs(s) >= 1.0]
    if moving.size == 0 or np.all(moving > 0) or np.all(moving < 0):
        reasons.append(
            "the axis never reverses: Coulomb friction and the offset cannot be told apart "
            "(the experiment needs steps both ways)"
        )
    vague = {
        k: std[k] / parameters[k]
        for k in ("mass_kg", "viscous_Ns_per_m")
        if std[k] > cfg.max_relative_std * abs(parameters[k])
    }
    if vague:
        listed = ", ".join(f"{k} +/-{100 * r:.0f} %" for k, r in vague.items())
        reasons.append(
            f"too little excitation: the estimate is too uncertain ({listed}); "
            "raise the injected noise or the duration"
        )
    return reasons


def _fit_percent(measured: Array, model: Array) -> float:
    var_y = float(np.var(measured))
    if var_y == 0.0:
        return 0.0
    return 100.0 * (1.0 - float(np.var(measured - model)) / var_y)

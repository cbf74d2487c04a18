"""From a perturbation test to the six physical parameters: the five steps of the paper, section 6.

1. (the record: input and outputs of a perturbation test)
2. SRIV estimate of the discrete two-output model with one denominator (`actuator.identification.sriv`);
3. model assessment, R_T^2 per output and overall (`fit_percent`);
4. exact inverse ZOH to continuous time (`actuator.model.statespace.DiscreteTF.to_continuous`);
5. algebraic transform to R, L, D, J, Kt, Ke (`actuator.identification.physics`), then a maximum-likelihood
   refinement on the physical parameters (`actuator.identification.refine`) and their standard deviations.

Every record passes the acceptance rules (`actuator.identification.acceptance`) first and last.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from actuator.identification.acceptance import (
    AcceptanceConfig,
    check_estimate,
    check_raw,
    missing_counts,
    non_physical,
)
from actuator.identification.kernels import observed_var, residual_var
from actuator.identification.model_output import COULOMB_SMOOTHING_SIGMAS, coulomb_shape
from actuator.identification.physics import (
    IDENTIFIABLE_NAMES,
    Closure,
    identifiable_from_tf,
    numerical_jacobian,
    physical_jacobian,
    with_coulomb,
)
from actuator.identification.refine import Refinement, friction_score, refine
from actuator.identification.sriv import sriv
from actuator.model.statespace import DiscreteTF

__all__ = ["AnalysisResult", "analyze", "fit_percent"]

Array = NDArray[np.float64]


@dataclass
class AnalysisResult:
    """The analysis-result contract (docs/api.md), plus diagnostics.

    Attributes
    ----------
    parameters, std : dict
        ``{R, L, D, J, Kt, Ke}`` and their standard deviations [SI]; empty when refused.
    fit_percent : dict
        ``{current, speed, overall}``: R_T^2 x 100 of the model output against the measurement.
    accepted : bool
        False when the record cannot support an estimate.
    reasons : list of str
        Why it was refused, in plain words.
    missing_samples : dict
        ``{current, speed}``: output samples missing from the record (NaN, JSON null: lost
        frames), left out of the fit; empty when the record was refused before they were counted.
    diagnostics : dict
        Iterations, noise estimates and the discrete model (extra, not part of the contract).
    model_output : ndarray or None
        Model current [A] and speed [rad/s], shape (2, n), for plotting against the data.
    referred : dict or None
        For a record with a temperature: ``{temperature_c, temperature_std_k, parameters, std}``,
        the parameters referred to 20 C (`actuator.model.thermal.refer`); None otherwise, and then
        absent from the JSON.
    not_identified : dict
        Parameters the test cannot determine, each with the reason (a current-driven test: R, L,
        Ke, `actuator.identification.mechanical`); empty, and absent from the JSON, otherwise.
    """

    parameters: dict[str, float] = field(default_factory=dict)
    std: dict[str, float] = field(default_factory=dict)
    fit_percent: dict[str, float] = field(default_factory=dict)
    accepted: bool = False
    reasons: list[str] = field(default_factory=list)
    missing_samples: dict[str, int] = field(default_factory=dict)
    diagnostics: dict[str, Any] = field(default_factory=dict)
    model_output: Array | None = None
    referred: dict[str, Any] | None = None
    not_identified: dict[str, str] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the contract (plus ``missing_samples`` and ``diagnostics``, and
        ``referred`` when the record had a temperature)."""
        out = {
            "parameters": self.parameters,
            "std": self.std,
            "fit_percent": self.fit_percent,
            "accepted": self.accepted,
            "reasons": self.reasons,
            "missing_samples": self.missing_samples,
            "diagnostics": self.diagnostics,
        }
        if self.referred is not None:
            out["referred"] = self.referred
        if self.not_identified:
            out["not_identified"] = self.not_identified
        return out


def fit_percent(measured: Array, model: Array) -> float:
    """The paper's coefficient of determination in percent, ``(1 - var(y - yhat) / var(y)) 100``.

    Parameters
    ----------
    measured, model : ndarray, shape (n,)
        Measured output and model output, same unit; missing (NaN) measurements are left out.
    """
    seen = np.isfinite(measured)[None, :]
    y, yhat = (
        np.ascontiguousarray(measured, dtype=float)[None, :],
        np.ascontiguousarray(model, dtype=float)[None, :],
    )
    var_y = float(observed_var(y, seen)[0])
    if var_y == 0.0:
        return 0.0
    return 100.0 * (1.0 - float(residual_var(y, yhat, seen)[0]) / var_y)


Samples = ArrayLike | Sequence[float | None]


def _as_array(x: Samples) -> Array:
    """Samples as floats, with ``None`` (JSON null) as NaN so that the rules can count it."""
    if isinstance(x, list):
        x = [np.nan if v is None else v for v in x]
    return np.asarray(x, dtype=float)


def analyze(
    u: Samples,
    i: Samples,
    w: Samples,
    rate_hz: float | None,
    *,
    amplifier_gain: float = 1.0,
    known: Mapping[str, float] | None = None,
    supply_v: float | None = None,
    current_limit_a: float | None = None,
    config: AcceptanceConfig | None = None,
    keep_model_output: bool = False,
) -> AnalysisResult:
    """Estimate R, L, D, J, Kt, Ke with standard deviations from one perturbation test.

    Parameters
    ----------
    u : array_like, shape (n,)
        Amplifier input [V] (the motor voltage is ``amplifier_gain * u``), from rest.
    i : array_like, shape (n,)
        Measured motor current [A]; NaN or None marks a missing sample (a lost frame).
    w : array_like, shape (n,)
        Measured motor speed [rad/s]; NaN or None marks a missing sample.
    rate_hz : float or None
        Sample rate [Hz].
    amplifier_gain : float
        Ag [V/V].
    known : mapping, optional
        Known ``Ke``, ``Kt`` and/or ``J`` in SI units (see
        `actuator.identification.physics.Closure`). A known Kt or J replaces the Kt = Ke relation
        that fixes the mechanical scale; a known Ke is held instead of estimated, but does not fix
        that scale (Ke is identified by the data anyway), so with Ke alone Kt = Ke still holds.
        ``diagnostics["closure"]`` says which was used.
    supply_v, current_limit_a : float, optional
        Drive limits, when known, for the saturation rules.
    config : AcceptanceConfig, optional
        Thresholds of the acceptance rules.
    keep_model_output : bool
        Keep the model's current and speed in the result (for plots).

    Returns
    -------
    AnalysisResult
        Accepted with parameters, std and fit; or refused with reasons and no numbers.

    Notes
    -----
    Missing output samples are not interpolated: the model output depends on u only, so they are
    left out of the likelihood and the standard deviations are those of the observed samples.
    Up to `AcceptanceConfig.max_missing_fraction` of each output may be missing, in runs of at
    most `AcceptanceConfig.max_missing_run` samples; the counts are in ``missing_samples``.
    """
    config = config or AcceptanceConfig()
    signals = {"u": _as_array(u), "i": _as_array(i), "w": _as_array(w)}
    try:
        closure = Closure.from_known(known)
    except ValueError as exc:
        return AnalysisResult(reasons=[str(exc)])
    reasons = check_raw(
        signals,
        rate_hz,
        config,
        amplifier_gain=amplifier_gain,
        supply_v=supply_v,
        current_limit_a=current_limit_a,
    )
    missing = missing_counts(signals) if len({v.size for v in signals.values()}) == 1 else {}
    if reasons:
        return AnalysisResult(reasons=reasons, missing_samples=missing)
    assert rate_hz is not None
    result = _estimate(signals, float(rate_hz), amplifier_gain, closure, config, keep_model_output)
    result.missing_samples = missing
    return result


def _estimate(
    signals: dict[str, Array],
    rate_hz: float,
    amplifier_gain: float,
    closure: Closure,
    config: AcceptanceConfig,
    keep_model_output: bool,
) -> AnalysisResult:
    dt = 1.0 / rate_hz
    u = signals["u"]
    y = np.vstack([signals["i"], signals["w"]])
    # The refinement that follows is the final estimator; SRIV only has to be close to it.
    discrete = sriv(u, y, tol=1e-5)
    try:
        q0 = identifiable_from_tf(DiscreteTF(discrete.a, discrete.b, dt).to_continuous(), amplifier_gain)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return AnalysisResult(reasons=[f"no continuous-time model: {exc}"])
    fixed = np.zeros(5, dtype=bool)
    if closure.Ke is not None:
        q0[2] = closure.Ke
        fixed[2] = True
    if not np.all(np.isfinite(q0) & (q0 > 0)):
        return AnalysisResult(reasons=[non_physical(dict(zip(IDENTIFIABLE_NAMES, q0.tolist(), strict=True)))])
    try:
        with np.errstate(all="ignore"):  # divergence is caught below, as a reason
            ml = refine(u, y, q0, dt, amplifier_gain, fixed=fixed)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return AnalysisResult(reasons=[f"the maximum-likelihood refinement failed: {exc}"])
    if not ml.converged or not np.all(np.isfinite(ml.q) & (ml.q > 0)):
        return AnalysisResult(
            reasons=["the model fit does not converge: the data are not explained by the actuator model"]
        )
    params, std, coulomb, std_white = _physical(u, y, ml, dt, amplifier_gain, fixed, closure, config)
    if coulomb is not None:
        ml = coulomb.pop("fit")
        reversals = _reversals(ml.yhat[1], float(np.sqrt(ml.noise_var[1])))
        if reversals > config.max_reversals_with_coulomb:
            reason = (
                f"the motor reverses {reversals} times during the test while Coulomb friction "
                f"({coulomb['torque_Nm']:.3g} N m) is significant: the stick-slip at each reversal is "
                "outside the model; test with a DC offset (the default design) so that it turns one way"
            )
            return AnalysisResult(reasons=[reason])
    fits = {
        "current": fit_percent(y[0], ml.yhat[0]),
        "speed": fit_percent(y[1], ml.yhat[1]),
    }
    fits["overall"] = 0.5 * (fits["current"] + fits["speed"])
    diagnostics = {
        "samples": int(u.size),
        "sriv_iterations": discrete.iterations,
        "sriv_converged": discrete.converged,
        "refine_iterations": ml.iterations,
        "closure": closure.describe(),
        # What the std would be if the residuals were white (the inverse information alone).
        "std_white_noise": std_white,
        "noise_std": {"current": float(np.sqrt(ml.noise_var[0])), "speed": float(np.sqrt(ml.noise_var[1]))},
        "discrete_model": {"a": discrete.a.tolist(), "b": discrete.b.tolist(), "dt": dt},
    }
    if coulomb is not None:
        diagnostics["coulomb"] = coulomb
    reasons = check_estimate(params, std, fits, config)
    result = AnalysisResult(
        parameters=params if not reasons else {},
        std=std if not reasons else {},
        fit_percent={k: round(v, 3) for k, v in fits.items()},
        accepted=not reasons,
        reasons=reasons,
        diagnostics=diagnostics,
    )
    if keep_model_output:
        result.model_output = ml.yhat
    return result


def _reversals(speed: Array, noise_std: float) -> int:
    """How often the (model) speed changes sign, ignoring wiggles within the noise around zero."""
    moving = np.sign(speed[np.abs(speed) > 3.0 * noise_std])
    return int(np.count_nonzero(np.diff(moving) != 0))


def _physical(
    u: Array,
    y: Array,
    ml: Refinement,
    dt: float,
    gain: float,
    fixed: Array,
    closure: Closure,
    config: AcceptanceConfig,
) -> tuple[dict[str, float], dict[str, float], dict[str, Any] | None, dict[str, float]]:
    """Physical parameters and std from the ML fit, with Coulomb friction when the data show it.

    Returns the parameters, their std, the Coulomb fit (or None) and the std that the inverse
    information alone gives (white residuals assumed), for diagnostics.

    A score test first asks whether a friction torque opposing the motion explains the data
    better; only then is the larger model fitted, and kept if the likelihood ratio confirms it.
    Without Coulomb friction the statistic is chi-square with one degree of freedom, so the
    default threshold of 25 adds the term to about one record in two million by chance.
    """
    plain = closure.physical(ml.q).as_dict()
    jac = physical_jacobian(ml.q, closure)

    def stds(jac: Array, cov: Array | None) -> dict[str, float]:
        var = np.diag(jac @ cov @ jac.T) if cov is not None else np.full(len(plain), np.nan)
        return dict(zip(plain, np.sqrt(np.maximum(var, 0.0)).tolist(), strict=True))

    plain_std = stds(jac, ml.covariance)
    speed = ml.yhat[1]
    smoothing = COULOMB_SMOOTHING_SIGMAS * float(np.sqrt(ml.noise_var[1]))
    shape = coulomb_shape(speed, smoothing)
    if friction_score(u, y, ml, dt, gain, torque_shape=shape) < config.coulomb_score:
        return plain, plain_std, None, stds(jac, ml.covariance_white)
    big = refine(u, y, ml.q, dt, gain, fixed=fixed, torque_shape=shape)
    lr = float(np.sum(ml.n_observed * np.log(ml.noise_var / big.noise_var)))
    if big.tau is None or big.tau <= 0 or lr < config.coulomb_score:
        return plain, plain_std, None, stds(jac, ml.covariance_white)
    mean_speed = float(np.mean(np.abs(big.yhat[1])))

    def six(z: Array) -> Array:
        return np.array(with_coulomb(z[:5], float(z[5]), closure, mean_speed)[0].as_array())

    z = np.append(big.q, big.tau)
    jac = numerical_jacobian(six, z)
    params_p, tc = with_coulomb(big.q, big.tau, closure, mean_speed)
    params = params_p.as_dict()
    std = stds(jac, big.covariance)
    viscous = closure.physical(big.q)
    info = {
        "fit": big,
        "torque_Nm": tc,
        "viscous_D": viscous.D,
        "mean_speed_rad_s": mean_speed,
        "likelihood_ratio": lr,
        # What the torque's shape was made from, so that a plot redraws the fitted model.
        "smoothing_rad_s": smoothing,
        "shape_parameters": plain,
    }
    return params, std, info, stds(jac, big.covariance_white)

"""Closed-loop identification of the control model (paper, section 4.1) from demand and position.

The model and its discrete form are `actuator.identification.closed_loop_model`; this module
estimates it (`identify_loop`).

Why refined IV, and why it is consistent in closed loop
-------------------------------------------------------
Under position control the demand is computed from the measured position, so it carries the
measurement noise of earlier samples. Least squares on an equation-error form (ARX, or the
inverse model on differentiated positions) has the noisy output itself, or its derivatives, in the
regressors: correlated with the equation error, hence biased, in open as in closed loop. The
refined instrumental variable (RIV, Young 1985) estimate uses instead regressors built from the
*noise-free* output of the auxiliary model driven by the demand (here the sensitivities of the
simulated position with respect to the parameters, which for this model are the instruments of
RIV) and prefilters everything with the inverse of the noise model. At convergence the IV
equations ``sum_k zeta(k) eps(k) = 0`` are the gradient conditions of the maximum-likelihood fit
of the model with its noise model.

In open loop the instruments are independent of the noise altogether, which is why SRIV is
consistent for noise of any colour. In closed loop they are not: the demand at sample ``k - 1``
depends on the noise up to ``k - 1``. The model is strictly proper (the demand acts one sample
later), so the instruments at sample ``k`` are built from the demand up to ``k - 1``; they are
uncorrelated with the (prefiltered) error at ``k`` exactly when that error is white. So:

- with white position noise (an encoder, the simulator) the SRIV estimate (``noise_order = 0``,
  the default) is consistent in closed loop too, and it is the output-error maximum-likelihood
  estimate: its covariance ``sigma^2 (Psi Psi')^-1`` is the Cramer-Rao bound at the estimate;
- with coloured residuals (on a real rig, unmodelled friction makes the simulated position drift
  away slowly) the white-noise covariance is far too optimistic. The standard deviations are then
  the sandwich ``(Psi Psi')^-1 S (Psi Psi')^-1`` with ``S`` the long-run covariance of the scores
  ``psi(k) eps(k)`` (batch means over blocks ten times the residual's correlation time), chosen
  automatically by a portmanteau test of the residual. A closed-loop bias of the order of the
  model error remains possible; ``noise_order > 0`` whitens the residual with an autoregressive
  noise model ``D(q)`` (full RIV, the prefilter ``D`` applied to everything), which removes it when
  the noise really is autoregressive, at the price of weighting the fit towards high frequencies.
  Instruments from the reference (CLRIV, with the controller known) would need neither, but the
  record carries no controller model and its reference is optional.

Coulomb friction needs the sign of the velocity, which is not measured. It is taken from the
model's own simulated velocity (noise-free, in the IV spirit: numerically differentiated
positions would put noise in a regressor), refreshed at every iteration, and smoothed over a small
velocity band ``+/- v_band`` (a linear ramp through zero, which also stands for the stiction that
holds a stopped axis): ``s = clip(v / v_band, -1, 1)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import signal
from scipy.fft import next_fast_len

from actuator.identification.closed_loop_acceptance import (
    LoopAcceptance,
    _check_estimate,
    _check_raw,
    _fit_percent,
)
from actuator.identification.closed_loop_model import (
    LOAD_PARAMETER_NAMES,
    Array,
    Samples,
    _as_array,
    _basis,
    _free_response,
    _friction_shape,
    _velocity_response,
)

__all__ = ["LoopIdResult", "identify_loop"]


@dataclass
class LoopIdResult:
    """Result of `identify_loop`: the ``ema identify-loop`` contract, plus diagnostics.

    Attributes
    ----------
    parameters, std : dict
        ``mass_kg`` [kg], ``viscous_Ns_per_m`` [N s/m], ``coulomb_N`` [N], ``offset_N`` [N] and
        their standard deviations; empty when refused.
    fit_percent : dict
        ``{"position": R_T^2 x 100}`` of the simulated against the measured position.
    accepted : bool
    reasons : list of str
        Why the record was refused, in plain words.
    diagnostics : dict
        Iterations, noise model, the continuous model (extra, not part of the contract).
    simulated : ndarray or None
        The model's simulated position [m] (for plots), when asked for.
    covariance : ndarray or None
        Covariance of the four parameters, in `LOAD_PARAMETER_NAMES` order.
    """

    parameters: dict[str, float] = field(default_factory=dict)
    std: dict[str, float] = field(default_factory=dict)
    fit_percent: dict[str, float] = field(default_factory=dict)
    accepted: bool = False
    reasons: list[str] = field(default_factory=list)
    diagnostics: dict[str, Any] = field(default_factory=dict)
    simulated: Array | None = None
    covariance: Array | None = None

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the contract (plus ``diagnostics``)."""
        return {
            "parameters": self.parameters,
            "std": self.std,
            "fit_percent": self.fit_percent,
            "accepted": self.accepted,
            "reasons": self.reasons,
            "diagnostics": self.diagnostics,
        }


# --- estimation -----------------------------------------------------------------------------


@dataclass
class _Fit:
    alpha: float
    lin: Array  # beta, gamma, delta, x0, v0
    cost: float
    pos: Array
    vel: Array
    filt: Array  # prefiltered basis, (5, n - skip)
    yf: Array  # prefiltered measurement
    resid: Array  # output-error residual (position), unfiltered
    gram_inv: Array  # inverse Gram matrix of filt


def _prefilter(d: Array, z: Array) -> Array:
    """``D(q) z``: FIR along the last axis, from rest (the first samples are dropped later)."""
    if d.size == 0:
        return z
    return np.asarray(signal.lfilter(np.concatenate([[1.0], d]), [1.0], z, axis=-1))


def _lsq(A: Array, y: Array) -> tuple[Array, Array]:
    """Least squares ``min |y - c @ A|`` over rows of A (shape (p, n)), by scaled normal equations.

    Returns the coefficients and ``(A A')^-1`` (a pseudo-inverse when singular). Rows that the
    data do not determine (all zero) get a zero coefficient.
    """
    G = A @ A.T
    scale = np.sqrt(np.diag(G)).copy()
    ok = scale > 0
    scale[~ok] = 1.0
    G = G / np.outer(scale, scale)
    G[~ok, :] = 0.0
    G[:, ~ok] = 0.0
    G[~ok, ~ok] = 1.0
    try:
        inv = np.linalg.inv(G)
    except np.linalg.LinAlgError:
        inv = np.linalg.pinv(G)
    inv = inv / np.outer(scale, scale)
    inv[~ok, :] = 0.0
    inv[:, ~ok] = 0.0
    return np.asarray(inv @ (A @ y), dtype=float), np.asarray(inv, dtype=float)


def _solve_linear(alpha: float, dt: float, u: Array, x: Array, s: Array, d: Array, skip: int) -> _Fit:
    pos, vel = _basis(alpha, dt, u, s)
    filt = _prefilter(d, pos)[:, skip:]
    y = _prefilter(d, x)[skip:]
    lin, gram_inv = _lsq(filt, y)
    r = y - lin @ filt
    return _Fit(alpha, lin, float(r @ r), pos, vel, filt, y, x - lin @ pos, gram_inv)


_H = 1e-6  # finite-difference step in log alpha


def _alpha_sensitivity(
    fit: _Fit, dt: float, u: Array, s: Array, d: Array, skip: int, *, central: bool = True
) -> Array:
    """``d xhat / d log alpha`` at fixed linear parameters, prefiltered.

    Only the combined acceleration input ``beta u - gamma s - delta`` and the initial velocity
    depend on ``alpha`` through the filter, so one row is filtered per side. Central differences
    for the covariance; a forward difference from the fit's own output (half the cost) for the
    Gauss-Newton steps.
    """
    beta, gamma, delta, x0, v0 = fit.lin
    f = (beta * u - gamma * s - delta)[None, :]

    def position(alpha: float) -> Array:
        _, dx = _velocity_response(alpha, dt, f, u.size)
        return np.asarray(np.cumsum(dx[0]) + v0 * _free_response(alpha, dt, u.size)[1], dtype=float)

    if central:
        up, down = position(fit.alpha * math.exp(_H)), position(fit.alpha * math.exp(-_H))
        return _prefilter(d, (up - down) / (2.0 * _H))[skip:]
    h = 1e-5
    base = fit.lin @ fit.pos - x0
    return _prefilter(d, (position(fit.alpha * math.exp(h)) - base) / h)[skip:]


def _alpha_step(fit: _Fit, sens: Array) -> tuple[float, float]:
    """Gauss-Newton step in ``log alpha``, the linear parameters projected out (variable projection).

    Returns the step and the standard deviation of ``log alpha`` it implies (white residual).
    """
    coef = fit.gram_inv @ (fit.filt @ sens)
    g_perp = sens - coef @ fit.filt
    r = fit.yf - fit.lin @ fit.filt
    denom = float(g_perp @ g_perp)
    if not denom > 0:
        return 0.0, math.inf
    std = math.sqrt(fit.cost / max(r.size, 1) / denom)
    return max(-0.7, min(0.7, float(g_perp @ r) / denom)), std


def _linear_std(fit: _Fit) -> Array:
    """Standard deviations of ``beta, gamma, delta`` for a white residual (for the stopping rule)."""
    var = np.maximum(np.diag(fit.gram_inv)[:3], 0.0) * fit.cost / max(fit.yf.size, 1)
    return np.asarray(np.sqrt(var), dtype=float)


def _start(u: Array, x: Array, dt: float, g: float) -> tuple[float, Array]:
    """A starting ``alpha`` [1/s] and friction sign from an inverse-model fit on smoothed positions.

    Only a start: the smoothed, differentiated position is noisy, which is why it is not used
    after the first iteration (the model's simulated velocity replaces it).
    """
    n = x.size
    cut = min(0.1, 20.0 * dt * 2.0)  # 20 Hz or a tenth of Nyquist, whichever is lower
    b, a = signal.butter(2, cut)
    xf = signal.filtfilt(b, a, x)
    v = np.gradient(xf, dt)
    acc = np.gradient(v, dt)
    s = _friction_shape(v, max(0.01 * float(np.sqrt(np.mean(v * v))), 1e-12))
    X = np.vstack([acc, v, s, np.ones(n)])
    theta, _ = _lsq(X, g * u)
    m, fv = float(theta[0]), float(theta[1])
    if m > 0 and fv > 0 and np.isfinite(fv / m):
        return fv / m, s
    return 1.0 / (n * dt), s  # a time constant as long as the record


def _ar_noise(resid: Array, order: int) -> Array:
    """AR coefficients ``d`` of ``D(q) xi = e``, ``D = 1 + d_1 q^-1 + ..`` by least squares."""
    if order <= 0:
        return np.zeros(0)
    r = resid - resid.mean()
    n = r.size
    X = np.vstack([r[order - j - 1 : n - j - 1] for j in range(order)])
    d = -_lsq(X, r[order:])[0]
    roots = np.roots(np.concatenate([[1.0], d]))
    outside = np.abs(roots) >= 0.999
    if outside.any():  # keep D minimum-phase and away from an exact differentiator
        roots[outside] = 0.999 * roots[outside] / np.abs(roots[outside])
        d = np.real(np.poly(roots))[1:]
    return np.asarray(d, dtype=float)


def identify_loop(
    demand: Samples,
    x: Samples,
    rate_hz: float | None,
    force_per_unit: float,
    *,
    config: LoopAcceptance | None = None,
    keep_simulated: bool = False,
    v_band: float | None = None,
) -> LoopIdResult:
    """Estimate mass, viscous and Coulomb friction and offset at the load from a closed-loop record.

    Parameters
    ----------
    demand : array_like, shape (n,)
        The demand signal sent to the drive [A, V, ...], held over each sample.
    x : array_like, shape (n,)
        Measured position at the load [m].
    rate_hz : float or None
        Sample rate [Hz].
    force_per_unit : float
        Force at the load per unit of demand [N/unit] (``Kt 2 pi N / lead`` for an EMA).
    config : LoopAcceptance, optional
        Thresholds and the noise-model order.
    keep_simulated : bool
        Keep the simulated position in the result (for plots).
    v_band : float, optional
        Velocity band of the smoothed friction sign [m/s]; default 1 % of the RMS simulated speed.

    Returns
    -------
    LoopIdResult
        Accepted with parameters, std and the position fit; or refused with reasons.

    Examples
    --------
    A noise-free record of a mass with friction driven by a slow sine plus random steps:

    >>> import numpy as np
    >>> from actuator.identification.closed_loop_model import simulate_position
    >>> t = np.arange(4000) / 1000.0
    >>> u = np.sin(2 * np.pi * t) + 0.2 * np.repeat(np.random.default_rng(1).standard_normal(200), 20)
    >>> truth = {"mass_kg": 2.0, "viscous_Ns_per_m": 6.0, "coulomb_N": 0.5, "offset_N": 0.1}
    >>> x, _ = simulate_position(truth, u, 1000.0, 10.0, v_band=1e-3, sweeps=50)
    >>> r = identify_loop(u, x, 1000.0, 10.0, v_band=1e-3)
    >>> [round(r.parameters[k], 4) for k in LOAD_PARAMETER_NAMES]
    [2.0, 6.0, 0.5, 0.1]
    """
    cfg = config or LoopAcceptance()
    u = _as_array(demand)
    y = _as_array(x)
    g = float(force_per_unit)
    reasons = _check_raw(u, y, rate_hz, g, cfg)
    if reasons:
        return LoopIdResult(reasons=reasons)
    assert rate_hz is not None
    dt = 1.0 / float(rate_hz)
    with np.errstate(all="ignore"):
        return _estimate(u, y, dt, g, cfg, keep_simulated, v_band)


def _estimate(
    u: Array, y: Array, dt: float, g: float, cfg: LoopAcceptance, keep: bool, v_band: float | None
) -> LoopIdResult:
    d = np.zeros(0)
    skip = 0
    alpha, s = _start(u, y, dt, g)
    fit = _solve_linear(alpha, dt, u, y, s, d, skip)
    alpha = fit.alpha * math.exp(_alpha_step(fit, _alpha_sensitivity(fit, dt, u, s, d, skip))[0])
    band = 0.0
    iterations = 0
    converged = False
    for iterations in range(1, cfg.max_iter + 1):
        v = fit.lin @ fit.vel
        band = v_band if v_band is not None else max(0.01 * float(np.sqrt(np.mean(v * v))), 1e-12)
        target = _friction_shape(v, band)
        # Relaxed update: the sign pattern and the parameters depend on each other, and the plain
        # fixed-point iteration can settle into a two-cycle (reversal times moving back and forth).
        s = s + 0.5 * (target - s)
        if cfg.noise_order > 0 and iterations > 1:
            d = _ar_noise(fit.resid, cfg.noise_order)
            skip = d.size
        old = np.append(math.log(fit.alpha), fit.lin[:3])
        fit = _solve_linear(alpha, dt, u, y, s, d, skip)
        # One Gauss-Newton step in log alpha per iteration, with the sign pattern refreshed.
        step, std_alpha = _alpha_step(fit, _alpha_sensitivity(fit, dt, u, s, d, skip, central=False))
        new = np.append(math.log(fit.alpha), fit.lin[:3])
        std = np.append(std_alpha, _linear_std(fit))
        # Noise-free data have no std to compare with: a relative floor of 1e-9 then.
        floor = np.maximum(std, 1e-9 * np.abs(new))
        change = float(np.max(np.abs(new - old) / np.maximum(floor, 1e-300)))
        if iterations > 2 and change < cfg.tol and abs(step) < cfg.tol * max(std_alpha, 1e-9):
            converged = True
            break
        alpha = fit.alpha * math.exp(step)
    return _result(fit, u, y, dt, g, s, d, skip, cfg, keep, iterations, converged, band)


def _long_run_scores(scores: Array, resid: Array) -> tuple[Array, int, float]:
    """Long-run covariance of the score series (batch means), its block length and whiteness.

    ``scores`` (p, n) are ``psi(k) eps(k)``. When the residual is white the batch-means estimate
    and ``sigma^2 Psi' Psi`` agree; when it is coloured only the former is honest. The block
    length is ten times the lag at which the residual's autocorrelation first falls below 0.1
    (at least 20 samples, at most a tenth of the record).
    """
    n = resid.size
    r = resid - resid.mean()
    size = next_fast_len(2 * n)
    spec = np.fft.rfft(r, size)
    acf = np.fft.irfft(spec * np.conj(spec), size)[: min(n, 20000)]
    acf = acf / acf[0] if acf[0] > 0 else acf
    below = np.flatnonzero(np.abs(acf) < 0.1)
    corr = int(below[0]) if below.size else n
    lags = min(20, n - 1)
    portmanteau = float(n * np.sum(acf[1 : lags + 1] ** 2)) / lags  # ~1 for white residuals
    block = int(min(max(10 * corr, 20), max(n // 10, 1)))
    nb = n // block
    sums = scores[:, : nb * block].reshape(scores.shape[0], nb, block).sum(axis=2)
    long_run = sums @ sums.T * (n / (nb * block))
    return long_run, block, portmanteau


def _result(
    fit: _Fit,
    u: Array,
    y: Array,
    dt: float,
    g: float,
    s: Array,
    d: Array,
    skip: int,
    cfg: LoopAcceptance,
    keep: bool,
    iterations: int,
    converged: bool,
    band: float,
) -> LoopIdResult:
    alpha = fit.alpha
    beta, gamma, delta = (float(v) for v in fit.lin[:3])
    xhat = fit.lin @ fit.pos
    fit_pct = _fit_percent(y, xhat)
    diagnostics: dict[str, Any] = {
        "samples": int(u.size),
        "iterations": iterations,
        "converged": converged,
        "noise_model": [1.0, *d.tolist()],
        "velocity_band_m_s": band,
        "continuous_model": {"alpha_per_s": alpha, "beta": beta, "gamma": gamma, "delta": delta},
        "initial": {"x0_m": float(fit.lin[3]), "v0_m_s": float(fit.lin[4])},
    }
    if not (np.isfinite(beta) and beta * g > 0 and np.isfinite(alpha) and alpha > 0):
        return LoopIdResult(
            fit_percent={"position": round(fit_pct, 3)},
            reasons=[
                "the fit gives a non-physical model (mass or viscous friction not positive): "
                "the record is not explained by the model M x'' + Fv x' + Fc sign(x') + offset = force"
            ],
            diagnostics=diagnostics,
        )
    # Covariance of z = (log alpha, beta, gamma, delta, x0, v0). Psi: the prefiltered sensitivities
    # of the simulated position (the instruments). White innovations: sigma^2 (Psi Psi')^-1, the
    # Cramer-Rao bound at the estimate. Coloured ones: the sandwich (Psi Psi')^-1 S (Psi Psi')^-1
    # with S the long-run covariance of the scores psi(k) eps(k).
    psi = np.vstack([_alpha_sensitivity(fit, dt, u, s, d, skip), fit.filt])
    eps = fit.yf - fit.lin @ fit.filt
    dof = max(eps.size - psi.shape[0] - d.size, 1)
    sigma2 = float(eps @ eps) / dof
    info = psi @ psi.T
    scale = np.sqrt(np.diag(info))
    scale[scale == 0] = 1.0
    try:
        inv = np.linalg.inv(info / np.outer(scale, scale)) / np.outer(scale, scale)
    except np.linalg.LinAlgError:
        inv = np.full((6, 6), np.inf)
    long_run, block, portmanteau = _long_run_scores(psi * eps, eps)
    white = portmanteau < 3.0
    cov_z = sigma2 * inv if white else inv @ long_run @ inv
    m = g / beta
    params = np.array([m, alpha * m, gamma * m, delta * m])
    # Jacobian of (M, Fv, Fc, c0) w.r.t. (log alpha, beta, gamma, delta).
    jac = np.zeros((4, 6))
    jac[0, 1] = -m / beta
    jac[1, 0] = alpha * m
    jac[1, 1] = -alpha * m / beta
    jac[2, 1] = -gamma * m / beta
    jac[2, 2] = m
    jac[3, 1] = -delta * m / beta
    jac[3, 3] = m
    cov = jac @ cov_z @ jac.T
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    white_std = np.sqrt(np.maximum(np.diag(jac @ (sigma2 * inv) @ jac.T), 0.0))
    diagnostics["residual_std_m"] = float(np.std(fit.resid))
    diagnostics["innovation_std_m"] = math.sqrt(sigma2)
    diagnostics["residual_whiteness"] = portmanteau
    diagnostics["std_method"] = "white-noise information" if white else f"batch means, {block}-sample blocks"
    diagnostics["std_block_samples"] = None if white else block
    diagnostics["white_noise_std"] = dict(zip(LOAD_PARAMETER_NAMES, white_std.tolist(), strict=True))
    parameters = dict(zip(LOAD_PARAMETER_NAMES, params.tolist(), strict=True))
    stds = dict(zip(LOAD_PARAMETER_NAMES, std.tolist(), strict=True))
    reasons = _check_estimate(parameters, stds, fit_pct, s, cfg)
    if not converged:
        reasons.append(
            f"the estimate does not converge in {iterations} iterations: the friction sign and the "
            "parameters keep changing each other (stick-slip while the axis holds still is outside "
            "the model; keep the axis moving between the steps)"
        )
    result = LoopIdResult(
        parameters=parameters if not reasons else {},
        std=stds if not reasons else {},
        fit_percent={"position": round(fit_pct, 3)},
        accepted=not reasons,
        reasons=reasons,
        diagnostics=diagnostics,
        covariance=cov if not reasons else None,
    )
    if keep:
        result.simulated = xhat
    return result

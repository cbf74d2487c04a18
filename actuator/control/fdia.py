"""Sensor fault detection, isolation and accommodation (FDIA) with a bank of observers (paper, 5).

After Clark (1975), each test is an observer that leaves one sensor out, so that a fault of a
sensor shows in the tests that use it and not in the others. On the common model with the
current demand as input there are four relations between the three sensors and the known demand:

==========  ==================================================  ==================  =============
observer    model                                               uses                model error
==========  ==================================================  ==================  =============
C           current loop: the current follows the demand        demand, current     lag, supply
K           kinematics: ``dx/dt = lead / (2 pi N) w``           speed, position     none
V           mechanics: ``dw/dt = (Kt I - D w) / J``             current, speed      D, J, Kt, load
P           mechanics and kinematics, with a load state          current, position   D, J, Kt, load
==========  ==================================================  ==================  =============

A fault of the current sensor shows in C (and, through their input, in V and P, which then switch
to the reconstructed current at once); a fault of the speed sensor in K and V; a fault of the
position sensor in K and P. So C isolates the current sensor on its own; K says "speed or
position", and V and P say which. K is exact (no model error at all), so its threshold comes from
the sensor noise alone; V and P carry the model error, and their thresholds grow with the
acceleration the model predicts (a relative error on Kt/J and D/J, plus an unmodelled torque).

Each test's residual is its observer's one-step innovation, normalised by its standard deviation
(the Kalman filter's innovation variance from the noise model, exact from the first sample thanks
to precomputed start-up gains, plus the model-error term), and decided by a two-sided CUSUM on its
mean and a CUSUM on its square: a large jump raises the alarm within a sample or two, a small
persistent offset or extra noise accumulates until it does. The allowances and thresholds of the
CUSUMs are the hold time of the detection.

Observability decides reconstruction. Position is observable only from the position sensor: the
current and speed observers can only integrate it. So

* a flagged current is replaced by C run open loop on the demand (the drive's loop holds it);
* a flagged speed by P's estimate (from position and current);
* a flagged position by dead reckoning: the last healthy position plus the integral of the
  measured speed -- a random walk driven by the speed noise;
* speed and position flagged together leave only the current: V is run open loop and position is
  its integral. That is the weakest case, and it is allowed because the design permits two faults.

A reading that stops changing while the sensor's noise says it should (``frozen_samples``
identical samples) is flagged as well: that catches a lost or stuck sensor while the actuator is at
rest, where no model can see it. A flag clears when its sensor agrees with the reconstruction for
``clear_samples`` samples *and* its reading is alive; a flag raised by a model test also needs the
signal to have been away from zero meanwhile (agreement at zero proves nothing against a gain
fault). The observers that use the sensor are then re-synchronised to the measurement.

What the scheme cannot do: tell a slow drift of the speed sensor from a slow drift of the position
sensor (at rest in closed loop both leave the position reading still and the speed reading
non-zero, and no current distinguishes them); such a fault raises the kinematic alarm
(`FdiaStep.unisolated`) but no sensor flag. With two sensors flagged the third is not checked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import linalg

from actuator.model.params import (
    REFERENCE_CONSTANTS,
    REFERENCE_LIMITS,
    Constants,
    DriveLimits,
    PhysicalParams,
)
from actuator.model.simulate import SensorNoise
from actuator.model.statespace import zoh

__all__ = [
    "FdiaConfig",
    "FdiaDesign",
    "FdiaStep",
    "Gains",
    "ObserverBank",
    "design_fdia",
    "kalman_gains",
    "model_error_from_estimate",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class FdiaConfig:
    """Assumptions and tuning of the observer bank.

    Parameters
    ----------
    noise : SensorNoise
        Standard deviation of each sensor's noise (the sensors' specification) [A, rad/s, m].
    model_error : float
        Relative error allowed on the design model's Kt/J (0.25: a plant 10 % off in every
        parameter is inside; an identified model can narrow it, `model_error_from_estimate`).
    friction_error : float or None
        Relative error allowed on D/J (None: ``model_error``). An estimate's D is the equivalent
        viscous friction at the test's speed when there is Coulomb friction, so keep this wide.
    electrical_error : float or None
        Relative error allowed on R and Ke in the current-loop model (None: ``model_error``).
    unmodelled_torque_nm : float or None
        Torque the model may miss (Coulomb friction, load) [N m]; None: 2.5 % of the rated
        torque ``Kt * current_limit``.
    current_loop_tau_s : float
        Nominal time constant of the drive's current loop [s].
    current_loop_error : float
        Relative error of the current-loop model after a change of the demand.
    accel_noise : float
        Acceleration the speed observers treat as random, as a fraction of the actuator's largest
        (``Kt/J`` times the current limit), per sample: their bandwidth.
    load_noise : float
        Random-walk step of P's load state, as a fraction of the largest acceleration, per sample.
    allowance : float
        CUSUM allowance ``k`` [standard deviations].
    threshold : float
        CUSUM threshold ``h`` [standard deviations].
    variance_allowance, variance_threshold : float
        Allowance and threshold of the CUSUM on the squared normalised residual [variances].
    frozen_samples : int
        Identical consecutive readings that flag a sensor (0: never).
    clear_samples : int
        Consistent, live samples that clear a flag.
    """

    noise: SensorNoise = field(default_factory=SensorNoise)
    model_error: float = 0.25
    friction_error: float | None = None
    electrical_error: float | None = None
    unmodelled_torque_nm: float | None = None
    current_loop_tau_s: float = 1.0 / (2.0 * math.pi * 500.0)
    current_loop_error: float = 0.3
    accel_noise: float = 0.06
    load_noise: float = 0.001
    allowance: float = 1.0
    threshold: float = 12.0
    variance_allowance: float = 4.0
    variance_threshold: float = 50.0
    frozen_samples: int = 25
    clear_samples: int = 40


@dataclass(frozen=True)
class Gains:
    """Kalman gains of an observer with one measurement, from its start to the steady state.

    Attributes
    ----------
    gain : tuple of tuple of float
        Gain vector at each sample after a (re)start; the last one holds from then on.
    variance : tuple of float
        Innovation variance at each sample after a (re)start; the last one holds from then on.
    """

    gain: tuple[tuple[float, ...], ...]
    variance: tuple[float, ...]

    @property
    def steady_gain(self) -> tuple[float, ...]:
        """The steady-state gain vector."""
        return self.gain[-1]

    @property
    def steady_variance(self) -> float:
        """The steady-state innovation variance."""
        return self.variance[-1]


def kalman_gains(Phi: Array, H: Array, Q: Array, r: float, P0: Array, max_samples: int = 2000) -> Gains:
    """Time-varying Kalman gains from the initial covariance until they converge.

    The gains of a Kalman filter do not depend on the data, so the start-up of each observer is
    computed once, at design time, and its residuals are scaled correctly from the first sample.

    Parameters
    ----------
    Phi : ndarray, shape (n, n)
        State transition over a sample.
    H : ndarray, shape (n,)
        Measurement row.
    Q : ndarray, shape (n, n)
        Process noise covariance per sample.
    r : float
        Measurement noise variance.
    P0 : ndarray, shape (n, n)
        Covariance of the state the observer starts from (before its first measurement).
    max_samples : int
        Longest start-up kept.
    """
    P_ss = linalg.solve_discrete_are(Phi.T, H[:, None], Q, np.array([[r]]))
    s_ss = float(H @ P_ss @ H + r)
    k_ss = P_ss @ H / s_ss
    gains: list[tuple[float, ...]] = []
    variances: list[float] = []
    P = np.array(P0, dtype=float)
    for _ in range(max_samples):
        s = float(H @ P @ H + r)
        k = P @ H / s
        gains.append(tuple(float(v) for v in k))
        variances.append(s)
        if np.allclose(k, k_ss, rtol=1e-3, atol=0.0) and abs(s - s_ss) < 1e-3 * s_ss:
            break
        P = Phi @ (P - np.outer(k, H @ P)) @ Phi.T + Q
    gains.append(tuple(float(v) for v in k_ss))
    variances.append(s_ss)
    return Gains(tuple(gains), tuple(variances))


@dataclass(frozen=True)
class FdiaDesign:
    """The observer bank designed from one set of physical parameters (floats for the hot path).

    Attributes
    ----------
    dt : float
        Sample period [s].
    config : FdiaConfig
        The assumptions it was designed with.
    c : float
        Position per motor radian [m/rad].
    R, L, Ke : float
        Design model [ohm, H, V s/rad].
    gamma, beta : float
        ``Kt / J`` [rad/s^2 per A] and ``D / J`` [1/s].
    supply_v : float
        Supply voltage [V].
    a11, b1 : float
        Speed decay and gain of the current over a sample (eq. 3).
    i_now, i_prev : float
        Weights of the present and previous current sample in the current averaged over a sample.
    a_c, a_e : float
        Decay over a sample of the current loop and of the winding.
    emf_lag_gain : float
        Current the PI lags a rising back-emf by, per unit of acceleration [A per rad/s^2].
    k_c, s_c : float
        Gain and innovation variance [A^2] of C.
    k_obs, v_obs, p_obs : Gains
        Gains of K (on position), V (on speed) and P (on position, speed, load acceleration).
    s_k : float
        Exact steady innovation variance of K [m^2] (its input noise is shared by two samples).
    phi, gam : tuple
        P's transition matrix and current input over a sample.
    pww : float
        Steady posterior variance of P's speed [(rad/s)^2].
    g_v, lam_v, g_p, lam_p : float
        Innovation of V [rad/s] and peak innovation of P [m] per rad/s^2 of unmodelled
        acceleration, and how fast each observer forgets it (per sample).
    a_unmodelled : float
        Unmodelled acceleration the tests tolerate [rad/s^2].
    """

    dt: float
    config: FdiaConfig
    c: float
    R: float
    L: float
    Ke: float
    gamma: float
    beta: float
    supply_v: float
    a11: float
    b1: float
    i_now: float
    i_prev: float
    a_c: float
    a_e: float
    emf_lag_gain: float
    k_c: float
    s_c: float
    k_obs: Gains
    s_k: float
    v_obs: Gains
    p_obs: Gains
    phi: tuple[tuple[float, ...], ...]
    gam: tuple[float, ...]
    pww: float
    g_v: float
    lam_v: float
    g_p: float
    lam_p: float
    a_unmodelled: float


def model_error_from_estimate(
    parameters: dict[str, float], std: dict[str, float], *, n_std: float = 5.0, floor: float = 0.05
) -> float:
    """A `FdiaConfig.model_error` for a design from an estimate: ``n_std`` of its Kt/J uncertainty.

    Parameters
    ----------
    parameters, std : dict
        The analysis result's ``parameters`` and ``std`` [SI].
    n_std : float
        Standard deviations allowed.
    floor : float
        Smallest relative error allowed: the plant may change between tests, and the current loop
        is not ideal.

    Returns
    -------
    float
        Relative error of Kt/J, between ``floor`` and 0.25.
    """
    rel = math.hypot(std["Kt"] / parameters["Kt"], std["J"] / parameters["J"])
    return min(0.25, max(floor, n_std * rel))


def _scalar_gain(a: float, q: float, r: float) -> tuple[float, float]:
    """Steady-state Kalman gain and prior variance of ``x+ = a x + w``, ``y = x + v``."""
    p = float(linalg.solve_discrete_are(*(np.array([[v]]) for v in (a, 1.0, q, r)))[0, 0])
    return p / (p + r), p


def _kinematic_innovation_variance(k: float, alpha: float, sw: float, sx: float) -> float:
    """Exact innovation variance of K, whose input noise is shared by two successive samples."""
    # xi = [e_post(k), n_w(k)]; innovation = e_post(k-1) - alpha n_w(k-1) - alpha n_w(k) + n_x(k)
    A = np.array([[1.0 - k, -(1.0 - k) * alpha], [0.0, 0.0]])
    B = np.array([[-(1.0 - k) * alpha, -k], [1.0, 0.0]])
    Q = B @ np.diag([sw**2, sx**2]) @ B.T
    sigma = linalg.solve_discrete_lyapunov(A, Q)
    c = np.array([1.0, -alpha])
    return float(c @ sigma @ c + alpha**2 * sw**2 + sx**2)


def _current_weights(tau: float, dt: float) -> tuple[float, float, float]:
    """Decay of the current loop over a sample, and the weights of the samples at both ends in the
    current averaged over the sample (a first-order loop settling on a held demand)."""
    a_c = math.exp(-dt / tau)
    rho = tau / dt * (1.0 - a_c)
    i_now = (1.0 - rho) / (1.0 - a_c)
    return a_c, i_now, 1.0 - i_now


def design_fdia(
    params: PhysicalParams,
    *,
    dt: float = 1e-3,
    constants: Constants = REFERENCE_CONSTANTS,
    limits: DriveLimits = REFERENCE_LIMITS,
    config: FdiaConfig | None = None,
) -> FdiaDesign:
    """Design the observer bank from physical parameters.

    Parameters
    ----------
    params : PhysicalParams
        Design model [SI] (nominal, or the latest estimate).
    dt : float
        Sample period [s].
    constants : Constants
        Gear ratio and screw lead.
    limits : DriveLimits
        Supply voltage (for the current-loop model) and current limit (for the rated torque).
    config : FdiaConfig, optional
        Noise and tuning.

    Returns
    -------
    FdiaDesign

    Examples
    --------
    >>> from actuator.model.params import REFERENCE
    >>> d = design_fdia(REFERENCE)
    >>> round(math.sqrt(d.s_k) * 1e6, 2)  # K's innovation std [um]: position noise and integrated speed noise
    1.04
    """
    cfg = config or FdiaConfig()
    n = cfg.noise
    if min(n.i, n.w, n.x) <= 0:
        raise ValueError("the observer bank needs a positive noise level for every sensor")
    c = constants.position_per_rad
    beta, gamma = params.D / params.J, params.Kt / params.J
    a11 = math.exp(-beta * dt)
    b1 = gamma * (1.0 - a11) / beta
    tau = cfg.current_loop_tau_s
    a_c, i_now, i_prev = _current_weights(tau, dt)
    i_noise = b1**2 * (i_now**2 + i_prev**2) * n.i**2  # the measured current drives V and P
    k_c, p_c = _scalar_gain(a_c, (cfg.current_loop_error * 0.1) ** 2, n.i**2)
    alpha = c * dt / 2.0
    one = np.eye(1)
    k_obs = kalman_gains(one, one[0], 2.0 * alpha**2 * n.w**2 * one, n.x**2, n.x**2 * one)
    s_k = _kinematic_innovation_variance(k_obs.steady_gain[0], alpha, n.w, n.x)
    a_max = gamma * limits.current_limit_a  # the largest acceleration [rad/s^2]: the scale of the tuning
    q_v = (cfg.accel_noise * a_max * dt) ** 2 + i_noise
    v_obs = kalman_gains(a11 * one, one[0], q_v * one, n.w**2, n.w**2 * one)
    lam_v = a11 * (1.0 - v_obs.steady_gain[0])
    torque = cfg.unmodelled_torque_nm
    if torque is None:
        torque = 0.025 * params.Kt * limits.current_limit_a
    a_unmodelled = torque / params.J
    Phi, Gam, p_obs, pww, g_p, lam_p = _position_observer(params, c, dt, cfg, q_v, a_unmodelled, a_max)
    return FdiaDesign(
        dt=dt,
        config=cfg,
        c=c,
        R=params.R,
        L=params.L,
        Ke=params.Ke,
        gamma=gamma,
        beta=beta,
        supply_v=limits.supply_v,
        a11=a11,
        b1=b1,
        i_now=i_now,
        i_prev=i_prev,
        a_c=a_c,
        a_e=math.exp(-dt * params.R / params.L),
        emf_lag_gain=params.Ke * tau / params.R,
        k_c=k_c,
        s_c=p_c + n.i**2,
        k_obs=k_obs,
        s_k=s_k,
        v_obs=v_obs,
        p_obs=p_obs,
        phi=tuple(tuple(float(v) for v in row) for row in Phi),
        gam=tuple(float(v) for v in Gam[:, 0]),
        pww=pww,
        g_v=dt / (1.0 - lam_v),
        lam_v=lam_v,
        g_p=g_p,
        lam_p=lam_p,
        a_unmodelled=a_unmodelled,
    )


def _position_observer(
    p: PhysicalParams, c: float, dt: float, cfg: FdiaConfig, q_w: float, a_unmodelled: float, a_max: float
) -> tuple[Array, Array, Gains, float, float, float]:
    """Observer P on ``[x, w, d]`` (position, speed, load acceleration) from the position sensor.

    Returns its transition and input matrices, its gains, the steady posterior variance of its
    speed, the peak of its innovation for a unit step of unmodelled acceleration, and the rate at
    which it forgets such an error (the spectral radius of its error dynamics).
    """
    Ac = np.array([[0.0, c, 0.0], [0.0, -p.D / p.J, 1.0], [0.0, 0.0, 0.0]])
    Bc = np.array([[0.0], [p.Kt / p.J], [0.0]])
    Phi, Gam = zoh(Ac, Bc, dt)
    Q = np.diag([0.0, q_w, (cfg.load_noise * a_max) ** 2])
    H = np.array([1.0, 0.0, 0.0])
    r = cfg.noise.x**2
    P0 = np.diag([r, cfg.noise.w**2, a_unmodelled**2])
    gains = kalman_gains(Phi, H, Q, r, P0)
    K = np.array(gains.steady_gain)
    P_ss = linalg.solve_discrete_are(Phi.T, H[:, None], Q, np.array([[r]]))
    post = P_ss - np.outer(K, H @ P_ss)
    drive = Gam[:, 0] / (p.Kt / p.J)  # the state change per sample of 1 rad/s^2
    err = np.zeros(3)
    peak = 0.0
    for _ in range(2000):
        prior = Phi @ err + drive
        peak = max(peak, abs(float(prior[0])))
        err = prior - K * prior[0]
    E = (np.eye(3) - np.outer(K, H)) @ Phi
    lam = float(max(abs(np.linalg.eigvals(E))))
    return Phi, Gam, gains, float(post[1, 1]), peak, lam


@dataclass(slots=True)
class FdiaStep:
    """What the bank gives the loop at one sample.

    Attributes
    ----------
    i_used, w_used, x_used : float
        The signals for feedback: measured, or reconstructed while flagged [A, rad/s, m].
    i_hat, w_hat, x_hat : float
        The reconstructions from the observers that do not use the sensor [A, rad/s, m].
    residual_current, residual_velocity, residual_position : float
        Each sensor's reading minus its reconstruction [A, rad/s, m].
    threshold_current, threshold_velocity, threshold_position : float
        Five standard deviations of that residual [A, rad/s, m]: beyond this a reading is not
        consistent (the flags come from the CUSUM tests, `statistics`).
    fault_current, fault_velocity, fault_position : bool
        The flags.
    unisolated : bool
        The kinematic test has alarmed without isolating speed or position.
    statistics : tuple of float
        CUSUM statistics of the tests C, K, V, P [standard deviations]; the alarm level is
        `FdiaConfig.threshold`.
    z : tuple of float
        The normalised residuals of C, K, V, P at this sample (unit variance when healthy).
    """

    i_used: float
    w_used: float
    x_used: float
    i_hat: float
    w_hat: float
    x_hat: float
    residual_current: float
    residual_velocity: float
    residual_position: float
    threshold_current: float
    threshold_velocity: float
    threshold_position: float
    fault_current: bool
    fault_velocity: bool
    fault_position: bool
    unisolated: bool
    statistics: tuple[float, float, float, float]
    z: tuple[float, float, float, float]


class _Cusum:
    """CUSUMs of a normalised residual: two-sided on its mean, one-sided on its square.

    The mean tests catch offsets (a bias, a loss while moving); the square catches a residual
    that has become too large in spread without a consistent sign (extra noise, a lost current
    while the loop's own noise drives it). ``g`` is the larger, on the scale of the mean test's
    threshold. ``peak`` remembers it, decaying slowly, as the evidence for isolation.
    """

    __slots__ = ("g", "hi", "k", "k2", "lo", "peak", "ratio", "var")

    def __init__(self, k: float, k2: float, ratio: float) -> None:
        self.k = k
        self.k2 = k2
        self.ratio = ratio
        self.hi = self.lo = self.var = self.g = self.peak = 0.0

    def update(self, z: float) -> float:
        hi = self.hi + z - self.k
        lo = self.lo - z - self.k
        var = self.var + z * z - self.k2
        self.hi = hi if hi > 0.0 else 0.0
        self.lo = lo if lo > 0.0 else 0.0
        self.var = var if var > 0.0 else 0.0
        g = self.hi if self.hi > self.lo else self.lo
        gv = self.var * self.ratio
        if gv > g:
            g = gv
        self.g = g
        decayed = self.peak - 0.05
        self.peak = g if g > decayed else decayed
        return g

    def reset(self) -> None:
        self.hi = self.lo = self.var = self.g = self.peak = 0.0


class _Liveness:
    """Counts identical consecutive readings: a healthy, noisy sensor never repeats for long."""

    __slots__ = ("last", "same")

    def __init__(self) -> None:
        self.last = math.nan
        self.same = 0

    def update(self, y: float) -> int:
        self.same = self.same + 1 if y == self.last else 0
        self.last = y
        return self.same


class ObserverBank:
    """The four observers, their tests, the flags and the reconstructions for one actuator.

    Parameters
    ----------
    design : FdiaDesign
        From `design_fdia`.
    accommodate : bool
        Replace flagged signals by their reconstructions in what `update` returns as used
        (detection, isolation and the reconstructions themselves run either way).

    Notes
    -----
    Call `update` once per sample with the readings, then `set_demand` with the current demand
    the controller applied; time enters only through the sample index. The hot path uses plain
    floats and precomputed gains: no array is allocated per sample.

    ``suspended`` (set by the caller) stops every decision: while it is true the observers and
    the reconstructions still run, but no test takes evidence (the CUSUMs stand still), no flag is
    raised or cleared, and a frozen reading flags nothing. A loop that cannot keep its sample
    period sets it: irregular samples, and demands that did not act when the loop assumes, make
    residuals that no sensor caused. Resume with `reset` (the observers start again on the
    readings), not by clearing it alone: the states have followed samples that do not fit.
    """

    def __init__(self, design: FdiaDesign, *, accommodate: bool = True) -> None:
        self.accommodate = accommodate
        self.suspended = False
        self._design(design)
        self.reset()

    def _design(self, d: FdiaDesign) -> None:
        self.design = d
        cfg = d.config
        self._h = cfg.threshold
        self._frozen = cfg.frozen_samples
        self._clear = cfg.clear_samples
        self._eps = cfg.model_error
        self._eps_d = cfg.model_error if cfg.friction_error is None else cfg.friction_error
        self._eps_e = cfg.model_error if cfg.electrical_error is None else cfg.electrical_error
        self._excited = (10.0 * cfg.noise.i, 10.0 * cfg.noise.w, 10.0 * cfg.noise.x)
        self._kp_nominal = d.L / cfg.current_loop_tau_s
        self._s_k_extra = d.s_k - d.k_obs.steady_variance  # K's shared input noise

    def redesign(self, design: FdiaDesign) -> None:
        """New gains and statistics (a new estimate); the states and flags carry over."""
        self._design(design)

    def reset(self) -> None:
        """Start from rest, with no flags."""
        cfg = self.design.config
        k, k2, ratio = cfg.allowance, cfg.variance_allowance, cfg.threshold / cfg.variance_threshold
        self.tests = tuple(_Cusum(k, k2, ratio) for _ in range(4))  # C, K, V, P
        self.live = (_Liveness(), _Liveness(), _Liveness())
        self.flags = [False, False, False]
        self._ok = [0, 0, 0]
        self._seen = [0.0, 0.0, 0.0]
        self._frozen_reason = [False, False, False]
        self._age = [0, 0, 0]  # samples since K, V, P (re)started: which start-up gain applies
        self.demand = 0.0
        self.i_hat = 0.0
        self.x_k = 0.0
        self.w_v = 0.0
        self.x_p = self.w_p = self.d_p = 0.0
        self._w_v_prior = 0.0
        self._p_prior = (0.0, 0.0, 0.0)
        self._z_c = 0.0
        self._k_gain = self.design.k_obs.steady_gain[0]
        self._v_gain = self.design.v_obs.steady_gain[0]
        self._p_gain = self.design.p_obs.steady_gain
        self._acc_p = self._accel = 0.0
        self._y_i = self._y_w = self._m_v = 0.0
        self._emf_lag = 0.0
        self._jump = 0.0
        self._var_dr = 0.0
        self._w_err = self._dr_bound = 0.0
        self._resynced = False
        self._prev: tuple[float, float, float] | None = None  # best i and w, and measured w, of k-1

    def set_demand(self, i_demand: float) -> None:
        """The current demand applied from this sample to the next [A]."""
        self.demand = i_demand

    # --- one sample ---------------------------------------------------------------------------

    def update(self, i_meas: float, w_meas: float, x_meas: float) -> FdiaStep:
        """Run the observers and the tests on one sample of readings [A, rad/s, m]."""
        d = self.design
        first = self._prev is None
        if first:  # the observers start on the readings
            self.x_k = self.x_p = x_meas
            self.w_v = self.w_p = w_meas
            self.i_hat = i_meas
            self._prev = (i_meas, w_meas, w_meas)
        assert self._prev is not None
        i_best_prev, w_best_prev, w_meas_prev = self._prev
        frozen = self._frozen_sensors(i_meas, w_meas, x_meas)
        hold = self.suspended
        if hold:
            frozen = (False, False, False)
        i_best, r_c, s_c = self._current(i_meas, w_best_prev, frozen[0], test=not first, decide=not hold)
        i_avg = d.i_now * i_best + d.i_prev * i_best_prev
        # The acceleration the model may have wrong: its relative errors times what it predicts.
        accel = self._eps * abs(d.gamma * i_avg) + self._eps_d * d.beta * abs(self.w_v)
        z_v = self._speed(i_avg, accel, w_meas)
        z_p = self._position(i_avg, accel, x_meas)
        if not self.flags[1]:
            w_pair = (w_meas_prev, w_meas)
        else:  # the speed is reconstructed: integrate the reconstruction
            w_pair = (w_best_prev, self._w_v_prior if self.flags[2] else self._p_prior[1])
        z_k, x_dr = self._kinematic(w_pair, x_meas)
        if first:
            # a start-up reading predicts nothing: the priors above are one sample stale, and a
            # loop that starts in motion (a restart) would see a jump of one sample's travel
            z_k = z_v = z_p = 0.0
        unisolated = False if hold else self._decide(z_k, z_v, z_p, frozen)
        w_best, w_hat, r_w, s_w, r_x, s_x = self._accommodate(w_meas, x_meas, x_dr, decide=not hold)
        self._prev = (i_best, w_best, w_meas)
        acc = self.accommodate
        flags = self.flags
        t = self.tests
        return FdiaStep(
            i_best if acc else i_meas,
            w_best if acc else w_meas,
            x_dr if (acc and flags[2]) else x_meas,
            self.i_hat,
            w_hat,
            x_dr,
            r_c,
            r_w,
            r_x,
            5.0 * math.sqrt(s_c),
            5.0 * math.sqrt(s_w),
            5.0 * math.sqrt(s_x),
            flags[0],
            flags[1],
            flags[2],
            unisolated,
            (t[0].g, t[1].g, t[2].g, t[3].g),
            (self._z_c, z_k, z_v, z_p),
        )

    def _frozen_sensors(self, i_m: float, w_m: float, x_m: float) -> tuple[bool, bool, bool]:
        n = self._frozen
        if n <= 0:
            return (False, False, False)
        li, lw, lx = self.live
        return (li.update(i_m) >= n, lw.update(w_m) >= n, lx.update(x_m) >= n)

    def _gain(self, n: int, gains: Gains) -> tuple[tuple[float, ...], float]:
        """The gain and innovation variance of observer n (0: K, 1: V, 2: P) at its present age."""
        age = self._age[n]
        last = len(gains.variance) - 1
        if age < last:
            self._age[n] = age + 1
            return gains.gain[age], gains.variance[age]
        return gains.gain[last], gains.variance[last]

    # --- the four observers ---------------------------------------------------------------------

    def _current(
        self, i_m: float, w_prev: float, frozen: bool, test: bool = True, decide: bool = True
    ) -> tuple[float, float, float]:
        """Observer C on the demand: test, flag and reconstruction of the current (``decide``
        False: the reconstruction only, no evidence taken, no flag changed)."""
        d = self.design
        prior, s = self._current_prior(w_prev)
        r = i_m - prior
        z = r / math.sqrt(s) if test else 0.0
        self._z_c = z
        g = self.tests[0].update(z) if decide else self.tests[0].g
        if not self.flags[0]:
            self.i_hat = prior + d.k_c * r
            if decide and (g > self._h or frozen) and self._can_flag():
                self._raise(0, frozen)
        else:
            self.i_hat = prior
            if decide:
                self._recover(0, z, frozen, prior)
        return (self.i_hat if self.flags[0] else i_m), r, s

    def _current_prior(self, w_prev: float) -> tuple[float, float]:
        """C's prediction of the current [A] and the variance of its residual [A^2].

        The drive's loop settles on the demand within a sample, less its lag behind a rising
        back-emf (a PI's ramp error, ``Ke tau dw/dt / R``); it cannot push more current than the
        supply allows against the back-emf and the resistance, nor change it faster.
        """
        d = self.design
        emf = d.Ke * w_prev
        i0 = self.i_hat
        accel = d.gamma * self.demand - d.beta * w_prev
        self._emf_lag = d.a_e * self._emf_lag + (1.0 - d.a_e) * d.emf_lag_gain * accel
        hi = (d.supply_v - emf) / d.R
        lo = (-d.supply_v - emf) / d.R
        wanted = self.demand - self._emf_lag
        target = min(max(wanted, lo), hi)
        step = target - i0
        slew = d.dt / d.L
        free = (1.0 - d.a_c) * step
        change = min(max(free, (-d.supply_v - emf - d.R * i0) * slew), (d.supply_v - emf - d.R * i0) * slew)
        # After a change the PI cannot follow linearly (it saturates, its integrator frozen) the
        # drive recovers over a few samples: the test remembers such changes briefly.
        jump = abs(step)
        if self._kp_nominal * jump + abs(emf) + d.R * abs(i0) < 0.9 * d.supply_v:
            jump = 0.0
        self._jump = jump if jump > 0.6 * self._jump else 0.6 * self._jump
        e = d.config.current_loop_error
        s = d.s_c + (e * d.a_c * step) ** 2 + (e * self._jump) ** 2 + (self._eps_e * self._emf_lag) ** 2
        # Near the supply limit the current depends on Ke and R, known only to the model error.
        margin = self._eps_e * (abs(emf) / d.R + abs(target))
        if wanted > hi - margin or wanted < lo + margin or change != free:
            s += margin * margin
        return i0 + change, s

    def _kinematic(self, w_pair: tuple[float, float], x_m: float) -> tuple[float, float]:
        """Observer K: position from the integral of speed. Returns its z and its prior [m]."""
        d = self.design
        alpha = d.c * d.dt / 2.0
        prior = self.x_k + alpha * (w_pair[0] + w_pair[1])
        self._var_dr += 2.0 * alpha**2 * d.config.noise.w**2
        if self.flags[1] and self.flags[2]:
            # Speed from the model alone: its error grows with the model error, and the
            # reckoned position's with its integral (a bound, not a variance).
            self._w_err += d.dt * (self._accel + d.a_unmodelled)
            self._dr_bound += d.c * d.dt * self._w_err
        else:
            self._w_err = 0.0
        gain, s = self._gain(0, d.k_obs)
        self._k_gain = gain[0]
        return (x_m - prior) / math.sqrt(s + self._s_k_extra), prior

    def _speed(self, i_avg: float, accel: float, w_m: float) -> float:
        """Observer V: speed from the current. Returns its normalised innovation."""
        d = self.design
        prior = d.a11 * self.w_v + d.b1 * i_avg
        # A relative error of Kt/J or D/J reaches V's innovation through its error dynamics (pole
        # lam_v): the bound is that filter applied to the modelled acceleration, with its sign, so
        # that zero-mean current noise does not widen the test as a sustained acceleration would.
        lam = d.lam_v
        self._y_i = lam * self._y_i + d.dt * d.gamma * i_avg
        self._y_w = lam * self._y_w + d.dt * d.beta * self.w_v
        self._m_v = m = self._eps * abs(self._y_i) + self._eps_d * abs(self._y_w) + d.g_v * d.a_unmodelled
        self._accel = accel
        self._w_v_prior = prior
        gain, s = self._gain(1, d.v_obs)
        self._v_gain = gain[0]
        return (w_m - prior) / math.sqrt(s + m * m)

    def _position(self, i_avg: float, accel: float, x_m: float) -> float:
        """Observer P: position, speed and load from the current. Returns its normalised innovation."""
        d = self.design
        (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = d.phi
        x, w, ld = self.x_p, self.w_p, self.d_p
        g0, g1, g2 = d.gam
        self._p_prior = (
            p00 * x + p01 * w + p02 * ld + g0 * i_avg,
            p10 * x + p11 * w + p12 * ld + g1 * i_avg,
            p20 * x + p21 * w + p22 * ld + g2 * i_avg,
        )
        self._acc_p = max(accel, d.lam_p * self._acc_p)
        m = d.g_p * (self._acc_p + d.a_unmodelled)
        self._p_gain, s = self._gain(2, d.p_obs)
        return (x_m - self._p_prior[0]) / math.sqrt(s + m * m)

    # --- decisions ------------------------------------------------------------------------------

    def _can_flag(self) -> bool:
        return sum(self.flags) < 2

    def _raise(self, n: int, frozen: bool = False) -> None:
        self.flags[n] = True
        self._ok[n] = 0
        self._seen[n] = 0.0
        self._frozen_reason[n] = frozen
        if n == 2:
            self._var_dr = self.design.config.noise.x**2

    def _decide(self, z_k: float, z_v: float, z_p: float, frozen: tuple[bool, bool, bool]) -> bool:
        """Update the K, V, P tests and the speed and position flags; True if K alarms unisolated.

        K (speed against position, exact) says that one of them is wrong; V and P, which use one
        each, say which. Without K, V or P alone flags its sensor only while the other is quiet
        and the current is trusted: a disturbance or model error upsets both alike.
        """
        tc, tk, tv, tp = self.tests
        h = self._h
        w_flag, x_flag = self.flags[1], self.flags[2]
        gv = tv.update(z_v)
        gp = tp.update(z_p)
        gk = tk.update(z_k) if not (w_flag or x_flag) else 0.0
        current_quiet = tc.peak < h
        if not self._can_flag():
            return False
        if w_flag:
            if frozen[2] or (gp > h and current_quiet):
                self._raise(2, frozen[2])
            return False
        if x_flag:
            if frozen[1] or (gv > h and current_quiet):
                self._raise(1, frozen[1])
            return False
        if frozen[1] or frozen[2]:
            self._raise(1 if frozen[1] else 2, True)
        elif gk > h:
            culprit = self._isolate(tv.peak, tp.peak)
            if culprit is None:
                return True
            self._raise(culprit)
        elif gv > h and tp.peak < h / 2 and current_quiet:
            self._raise(1)
        elif gp > h and tv.peak < h / 2 and current_quiet:
            self._raise(2)
        return False

    def _isolate(self, ev: float, ep: float) -> int | None:
        """Speed (1) or position (2) from the evidence of V and P, or None when they do not tell."""
        floor = self._h / 3.0
        if ev > floor and ev > 2.0 * ep:
            return 1
        if ep > floor and ep > 2.0 * ev:
            return 2
        return None

    def _recover(self, n: int, z: float, frozen: bool, value: float) -> None:
        """Clear flag n once the sensor has shown itself healthy.

        It must agree with its reconstruction (``value``) for ``clear_samples`` samples with a
        live reading. A flag raised by a model test must also have seen the signal away from zero
        (ten noise standard deviations) meanwhile: a gain fault, or a loss, is invisible at zero,
        so agreement there proves nothing. A flag whose reading was seen frozen clears on a live,
        agreeing reading alone: that the reading moves again is the evidence.
        """
        if frozen:
            self._frozen_reason[n] = True
        if frozen or self.live[n].same >= 5 or abs(z) > 5.0:
            self._ok[n] = 0
            self._seen[n] = 0.0
            return
        if abs(z) < 3.0:
            self._ok[n] += 1
            self._seen[n] = max(self._seen[n], abs(value))
        if self._ok[n] >= self._clear and (self._frozen_reason[n] or self._seen[n] > self._excited[n]):
            self.flags[n] = False
            self._ok[n] = 0
            self._on_clear(n)

    def _on_clear(self, n: int) -> None:
        """Re-synchronise the observers that use sensor n to its reading, and restart their tests."""
        tc, tk, tv, tp = self.tests
        if n == 0:
            tc.reset()
            return
        tk.reset()
        self._age[0] = 0
        if n == 1:
            tv.reset()
            self._age[1] = 0
            self.w_v = self.live[1].last
        else:
            tp.reset()
            self._age[2] = 0
            self.x_p = self.live[2].last
            self._resynced = True

    # --- reconstruction -------------------------------------------------------------------------

    def _accommodate(
        self, w_m: float, x_m: float, x_dr: float, decide: bool = True
    ) -> tuple[float, float, float, float, float, float]:
        """Measurement updates (skipping flagged sensors), reconstructions and recovery tests
        (``decide`` False: no recovery test).

        Returns the best speed (measured or reconstructed), the speed reconstruction, and the
        speed and position residuals against their reconstructions with their variances.
        """
        d = self.design
        w_flag, x_flag = self.flags[1], self.flags[2]
        prior = self._w_v_prior
        self.w_v = prior if w_flag else prior + self._v_gain * (w_m - prior)
        px, pw, pd = self._p_prior
        if not x_flag:
            r_p = x_m - px
            kx, kw, kd = self._p_gain
            px, pw, pd = px + kx * r_p, pw + kw * r_p, pd + kd * r_p
        self.x_p, self.w_p, self.d_p = px, pw, pd
        # Reconstructions from the observers that do not use the sensor.
        w_hat = self.w_v if (w_flag and x_flag) else self.w_p
        m_w = self._m_v
        s_w = d.config.noise.w**2 + d.pww + m_w * m_w
        s_x = d.config.noise.x**2 + self._var_dr + self._dr_bound**2
        r_w = w_m - w_hat
        r_x = x_m - x_dr
        frozen_after = self._frozen
        if w_flag and decide:
            self._recover(1, r_w / math.sqrt(s_w), 0 < frozen_after <= self.live[1].same, w_hat)
        if x_flag and decide:
            self._recover(2, r_x / math.sqrt(s_x), 0 < frozen_after <= self.live[2].same, x_dr)
        self._follow(x_m, x_dr)
        w_best = w_hat if self.flags[1] else w_m
        return w_best, w_hat, r_w, s_w, r_x, s_x

    def _follow(self, x_m: float, x_dr: float) -> None:
        """K follows the position used; while the position is flagged P follows the reckoning,
        while the speed is flagged V follows P."""
        w_flag, x_flag = self.flags[1], self.flags[2]
        if x_flag:
            self.x_k = self.x_p = x_dr
            if not w_flag:
                self.w_p = self.w_v
        elif w_flag:
            self.x_k = x_m
            self.w_v = self.w_p
        elif self._resynced:  # the position flag has just cleared: K restarts on the reading
            self._resynced = False
            self.x_k = x_m
            self._var_dr = 0.0
        else:
            self.x_k = x_dr + self._k_gain * (x_m - x_dr)
            self._var_dr = 0.0
            self._dr_bound = 0.0

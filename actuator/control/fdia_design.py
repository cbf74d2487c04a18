"""Sensor fault detection, isolation and accommodation (FDIA) with a bank of observers (paper, 5):
the design.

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

The run-time bank that uses this design is `actuator.control.fdia_bank.ObserverBank`.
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

__all__ = ["FdiaConfig", "FdiaDesign", "Gains", "design_fdia", "kalman_gains", "model_error_from_estimate"]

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

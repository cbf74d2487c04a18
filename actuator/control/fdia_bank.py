"""The run-time bank of sensor-fault observers: one step per control sample, flags and
reconstructed readings.

The scheme (the four observers, their tests, the reconstruction and what it cannot do) is
described in `actuator.control.fdia_design`, which designs the gains and thresholds this bank
runs with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from actuator.control.fdia_design import FdiaDesign, Gains
from actuator.control.fdia_detectors import Liveness, ResidualCusum

__all__ = ["FdiaStep", "ObserverBank"]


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
        self.tests = tuple(ResidualCusum(k, k2, ratio) for _ in range(4))  # C, K, V, P
        self.live = (Liveness(), Liveness(), Liveness())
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

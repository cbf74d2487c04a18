"""The actuator simulator (actuator.model.simulate).

Oracles: an independent integration of the model's ODEs (docs/model.md) (scipy.integrate.solve_ivp, one
interval per held input sample), closed-form steady states with and without Coulomb friction,
the requested noise levels, and the definition of rounding to an LSB.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from actuator.identification.signals import band_limited_noise
from actuator.model.params import REFERENCE, Constants, DriveLimits, PhysicalParams
from actuator.model.simulate import Quantisation, SensorNoise, simulate

OTHER = PhysicalParams(R=2.0, L=3e-3, D=1e-3, J=5e-4, Kt=0.1, Ke=0.1)
NO_LIMIT = DriveLimits(supply_v=1e6, current_limit_a=1e6)


def _ode_solution(p: PhysicalParams, c: Constants, u: np.ndarray, rate_hz: float) -> np.ndarray:
    """States [I, w, x] at t_k = k / rate from rest, integrating the ODEs with u held per sample."""

    def rhs(_t: float, s: np.ndarray, v: float) -> list[float]:
        i, w, _x = s
        return [
            (-p.R * i - p.Ke * w + c.amplifier_gain * v) / p.L,
            (p.Kt * i - p.D * w) / p.J,
            c.screw_lead_m / (2 * np.pi * c.gear_ratio) * w,
        ]

    dt = 1.0 / rate_hz
    out = np.zeros((3, u.size))
    s = np.zeros(3)
    for k in range(u.size - 1):
        sol = solve_ivp(rhs, (0.0, dt), s, args=(float(u[k]),), method="DOP853", rtol=1e-12, atol=1e-14)
        s = sol.y[:, -1]
        out[:, k + 1] = s
    return out


@pytest.mark.parametrize(
    ("p", "c"),
    [
        (REFERENCE, Constants()),
        (OTHER, Constants(amplifier_gain=2.0, gear_ratio=5.0, screw_lead_m=0.01)),
    ],
)
def test_noise_free_simulation_matches_an_independent_ode_integration(
    p: PhysicalParams, c: Constants
) -> None:
    rate = 1000.0
    u = band_limited_noise(150, rate, 100.0, 1.0, seed=3, offset=1.0)
    traj = simulate(p, u, rate, constants=c, limits=NO_LIMIT)
    ref = _ode_solution(p, c, u, rate)
    assert not traj.current_limited
    for got, want in zip((traj.i_true, traj.w_true, traj.x_true), ref, strict=True):
        assert_allclose(got, want, rtol=0, atol=1e-8 * np.abs(want).max())
    # Without noise or quantisation the sensors read the truth.
    assert_allclose(traj.i, traj.i_true, rtol=0, atol=0)
    assert_allclose(traj.w, traj.w_true, rtol=0, atol=0)
    assert_allclose(traj.x, traj.x_true, rtol=0, atol=0)


def test_outputs_are_sampled_before_the_input_acts() -> None:
    traj = simulate(REFERENCE, np.full(10, 2.0), 1000.0)
    assert traj.i_true[0] == 0.0 and traj.w_true[0] == 0.0 and traj.x_true[0] == 0.0
    assert traj.i_true[1] > 0.0
    assert_allclose(traj.t, np.arange(10) * 1e-3, rtol=0, atol=1e-15)


@pytest.mark.parametrize(("p", "gain", "u0"), [(REFERENCE, 1.0, 3.0), (OTHER, 2.0, -1.5)])
def test_steady_state_for_a_constant_input_matches_the_closed_form(
    p: PhysicalParams, gain: float, u0: float
) -> None:
    c = Constants(amplifier_gain=gain)
    traj = simulate(p, np.full(2000, u0), 1000.0, constants=c)
    w_ss = gain * p.Kt * u0 / (p.R * p.D + p.Kt * p.Ke)
    i_ss = p.D * w_ss / p.Kt
    # Slowest time constant ~35 ms for the reference, ~0.2 s for OTHER: settled after 2 s.
    assert traj.w_true[-1] == pytest.approx(w_ss, rel=1e-6)
    assert traj.i_true[-1] == pytest.approx(i_ss, rel=1e-6)
    dx = traj.x_true[-1] - traj.x_true[-2]
    assert dx == pytest.approx(c.position_per_rad * w_ss * 1e-3, rel=1e-6)


@pytest.mark.parametrize("noise", [SensorNoise(), SensorNoise(i=0.2, w=3.0, x=5e-6)])
def test_sensor_noise_has_the_requested_std(noise: SensorNoise) -> None:
    n = 20000
    u = band_limited_noise(n, 1000.0, 100.0, 1.0, seed=1, offset=1.0)
    traj = simulate(REFERENCE, u, 1000.0, noise=noise, seed=5)
    # The sample std of n Gaussian values has a relative standard error 1/sqrt(2n) = 0.5 %:
    # 3 % is six standard errors; the mean is within 5 standard errors std/sqrt(n).
    for meas, true, std in (
        (traj.i, traj.i_true, noise.i),
        (traj.w, traj.w_true, noise.w),
        (traj.x, traj.x_true, noise.x),
    ):
        err = meas - true
        assert err.std() == pytest.approx(std, rel=0.03)
        assert abs(err.mean()) < 5 * std / np.sqrt(n)
    # The three sensors' noises are independent (|corr| ~ 1/sqrt(n) = 0.007).
    e = np.vstack([traj.i - traj.i_true, traj.w - traj.w_true, traj.x - traj.x_true])
    assert np.all(np.abs(np.corrcoef(e)[np.triu_indices(3, 1)]) < 0.04)


def test_noise_is_deterministic_for_a_seed_and_differs_between_seeds() -> None:
    u = band_limited_noise(1000, 1000.0, 100.0, 1.0, seed=1, offset=1.0)
    a = simulate(REFERENCE, u, 1000.0, noise=SensorNoise(), seed=3)
    b = simulate(REFERENCE, u, 1000.0, noise=SensorNoise(), seed=3)
    c = simulate(REFERENCE, u, 1000.0, noise=SensorNoise(), seed=4)
    assert_allclose(a.i, b.i, rtol=0, atol=0)
    assert_allclose(a.w, b.w, rtol=0, atol=0)
    assert_allclose(a.x, b.x, rtol=0, atol=0)
    assert abs(np.corrcoef(a.w - a.w_true, c.w - c.w_true)[0, 1]) < 0.15


def test_quantisation_rounds_each_sensor_to_its_lsb() -> None:
    q = Quantisation(i=0.01, w=0.5, x=2e-6)
    u = band_limited_noise(2000, 1000.0, 100.0, 1.0, seed=2, offset=1.0)
    traj = simulate(REFERENCE, u, 1000.0, quantisation=q)
    for meas, true, lsb in (
        (traj.i, traj.i_true, q.i),
        (traj.w, traj.w_true, q.w),
        (traj.x, traj.x_true, q.x),
    ):
        assert lsb is not None
        steps = meas / lsb
        # Rounding to the nearest LSB: an integer number of steps, within half a step of the truth.
        assert_allclose(steps, np.round(steps), rtol=0, atol=1e-6)
        assert np.all(np.abs(meas - true) <= 0.5 * lsb * (1 + 1e-9))
        assert np.abs(meas - true).max() > 0.4 * lsb  # the rounding did happen


def test_quantisation_none_leaves_a_sensor_exact() -> None:
    u = band_limited_noise(500, 1000.0, 100.0, 1.0, seed=2, offset=1.0)
    traj = simulate(REFERENCE, u, 1000.0, quantisation=Quantisation(i=None, w=0.5, x=None))
    assert_allclose(traj.i, traj.i_true, rtol=0, atol=0)
    assert_allclose(traj.x, traj.x_true, rtol=0, atol=0)
    assert not np.array_equal(traj.w, traj.w_true)


@pytest.mark.parametrize(("gain", "u0"), [(1.0, 30.0), (2.0, 15.0), (1.0, -40.0)])
def test_motor_voltage_is_clipped_at_the_supply(gain: float, u0: float) -> None:
    limits = DriveLimits(supply_v=24.0, current_limit_a=1e6)
    traj = simulate(
        REFERENCE, np.full(1500, u0), 1000.0, constants=Constants(amplifier_gain=gain), limits=limits
    )
    v = np.sign(u0) * 24.0
    assert_allclose(traj.u_motor, v, rtol=0, atol=0)
    assert_allclose(traj.u, u0, rtol=0, atol=0)
    w_ss = REFERENCE.Kt * v / (REFERENCE.R * REFERENCE.D + REFERENCE.Kt * REFERENCE.Ke)
    assert traj.w_true[-1] == pytest.approx(w_ss, rel=1e-6)


def test_current_is_clamped_at_the_limit_on_a_large_step() -> None:
    # 24 V into 1 ohm would draw ~20 A before the back-emf builds up; the drive holds 10 A.
    traj = simulate(REFERENCE, np.full(1500, 24.0), 1000.0)
    assert traj.current_limited
    assert np.abs(traj.i_true).max() <= 10.0 + 1e-9
    assert np.abs(traj.i_true).max() >= 10.0 - 1e-6
    # The clamp only acts during the transient: the steady state is the unclamped closed form.
    w_ss = REFERENCE.Kt * 24.0 / (REFERENCE.R * REFERENCE.D + REFERENCE.Kt * REFERENCE.Ke)
    assert traj.w_true[-1] == pytest.approx(w_ss, rel=1e-6)
    assert traj.i_true[-1] == pytest.approx(REFERENCE.D * w_ss / REFERENCE.Kt, rel=1e-6)


def test_current_limited_is_false_when_the_limit_is_not_reached() -> None:
    traj = simulate(REFERENCE, np.full(500, 2.0), 1000.0)
    assert not traj.current_limited
    assert np.abs(traj.i_true).max() < 10.0


def test_current_limited_flag_is_set_with_coulomb_friction() -> None:
    # Same large step as above, with a little Coulomb friction: the current is clamped at
    # 10 A all the same, and the flag must say so.
    traj = simulate(REFERENCE, np.full(1500, 24.0), 1000.0, coulomb_nm=0.001)
    assert np.abs(traj.i_true).max() == pytest.approx(10.0, abs=1e-6)
    assert traj.current_limited


@pytest.mark.parametrize("u0", [0.1, -0.15])
def test_coulomb_friction_holds_the_shaft_below_breakaway(u0: float) -> None:
    # Tc = 0.01 N m needs I > Tc/Kt = 0.2 A; with the shaft stuck I -> u/R = |0.1..0.15| A.
    traj = simulate(REFERENCE, np.full(1000, u0), 1000.0, coulomb_nm=0.01)
    assert np.all(traj.w_true == 0.0)
    assert np.all(traj.x_true == 0.0)
    assert traj.i_true[-1] == pytest.approx(u0 / REFERENCE.R, rel=1e-9)


@pytest.mark.parametrize(
    ("p", "u0", "tc"), [(REFERENCE, 3.0, 0.01), (REFERENCE, -3.0, 0.01), (OTHER, 4.0, 0.05)]
)
def test_coulomb_friction_steady_state_balances_the_torques(p: PhysicalParams, u0: float, tc: float) -> None:
    # u = R I + Ke w and Kt I = D w + Tc sign(w): w = (Kt u / R - Tc sign(u)) / (D + Kt Ke / R).
    traj = simulate(p, np.full(3000, u0), 1000.0, coulomb_nm=tc)
    s = np.sign(u0)
    w_ss = (p.Kt * u0 / p.R - tc * s) / (p.D + p.Kt * p.Ke / p.R)
    i_ss = (u0 - p.Ke * w_ss) / p.R
    assert traj.w_true[-1] == pytest.approx(w_ss, rel=1e-6)
    assert traj.i_true[-1] == pytest.approx(i_ss, rel=1e-6)
    assert p.Kt * traj.i_true[-1] == pytest.approx(p.D * traj.w_true[-1] + tc * s, rel=1e-6)


def test_vanishing_coulomb_friction_converges_to_the_linear_model() -> None:
    # The sub-stepped path (dt/10 sub-steps, friction held per sub-step) against the exact ZOH
    # path: with Tc -> 0 only the stick-slip sub-step at the start differs, ~1e-4 relative.
    u = band_limited_noise(2000, 1000.0, 100.0, 1.0, seed=3, offset=1.0)
    lin = simulate(REFERENCE, u, 1000.0)
    nonlin = simulate(REFERENCE, u, 1000.0, coulomb_nm=1e-12)
    for a, b in ((lin.i_true, nonlin.i_true), (lin.w_true, nonlin.w_true), (lin.x_true, nonlin.x_true)):
        assert_allclose(b, a, rtol=0, atol=1e-3 * np.abs(a).max())


def test_linear_simulation_is_the_zoh_recursion_of_scipy_dlsim() -> None:
    from scipy import signal

    from actuator.model.statespace import state_space, zoh

    rate, c = 1000.0, Constants()
    u = band_limited_noise(4000, rate, 100.0, 2.0, seed=5, offset=2.0)
    traj = simulate(OTHER, u, rate, constants=c, limits=NO_LIMIT)
    A, B, _ = state_space(OTHER, Constants(1.0, c.gear_ratio, c.screw_lead_m))
    Ad, Bd = zoh(A, B, 1.0 / rate)
    _, y, _ = signal.dlsim((Ad, Bd, np.eye(3), np.zeros((3, 1)), 1.0 / rate), c.amplifier_gain * u)
    for got, want in zip((traj.i_true, traj.w_true, traj.x_true), y.T, strict=True):
        assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())

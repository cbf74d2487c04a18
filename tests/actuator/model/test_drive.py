"""The drive the loop sees (actuator.model.drive): PI current loop, limits, friction, sensors and faults.

Oracles: an independent integration of the model's equations (docs/model.md) (scipy.integrate.solve_ivp) under
the same digital PI; closed-form steady states (speed at the supply limit, stiction, the PI's ramp
error behind a rising back-emf); the requested noise levels; and each fault's definition.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from actuator.model.drive import CurrentLoop, Drive, SensorFault
from actuator.model.params import REFERENCE, Constants, DriveLimits, PhysicalParams
from actuator.model.simulate import SensorNoise

NO_LIMITS = DriveLimits(supply_v=1e6, current_limit_a=1e6)


def _reference_run(p: PhysicalParams, demand: np.ndarray, loop: CurrentLoop, dt: float) -> np.ndarray:
    """States [I, w, x] at the control instants: the same digital PI, the plant by solve_ivp."""
    c = Constants()
    wc = 2 * math.pi * loop.bandwidth_hz
    kp, ki = REFERENCE.L * wc, REFERENCE.R * wc
    h = dt / loop.substeps

    def rhs(_t: float, s: np.ndarray, v: float) -> list[float]:
        i, w, _x = s
        return [(-p.R * i - p.Ke * w + v) / p.L, (p.Kt * i - p.D * w) / p.J, c.position_per_rad * w]

    s = np.zeros(3)
    z = 0.0
    out = [s.copy()]
    for d in demand:
        for _ in range(loop.substeps):
            e = d - s[0]
            v = kp * e + z
            z += ki * h * e
            s = solve_ivp(rhs, (0, h), s, args=(v,), method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
        out.append(s.copy())
    return np.array(out[:-1]).T


def test_noise_free_drive_matches_an_independent_integration(rng: np.random.Generator) -> None:
    p = REFERENCE.scaled(R=1.1, L=0.9, J=1.2)  # the PI is tuned for the nameplate, not this plant
    demand = rng.uniform(-3, 3, 40)
    drive = Drive(p, limits=NO_LIMITS)
    got = []
    for d in demand:
        got.append((drive.i, drive.w, drive.x))
        drive.step(d)
    want = _reference_run(p, demand, CurrentLoop(), 1e-3)
    for row, ref in zip(np.array(got).T, want, strict=True):
        assert_allclose(row, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


def test_current_follows_the_demand_less_the_pi_ramp_error_of_a_rising_back_emf() -> None:
    # A PI with Ki = R wc lags a back-emf ramp Ke dw/dt by Ke (dw/dt) / (R wc).
    drive = Drive(REFERENCE)
    for _ in range(30):
        drive.step(2.0)
    accel = (REFERENCE.Kt * drive.i - REFERENCE.D * drive.w) / REFERENCE.J
    lag = REFERENCE.Ke * accel / (REFERENCE.R * 2 * math.pi * 500.0)
    assert 2.0 - drive.i == pytest.approx(lag, rel=0.05)


def test_speed_saturates_where_the_supply_meets_the_back_emf() -> None:
    drive = Drive(REFERENCE)
    for _ in range(3000):  # 3 s with the current limit demanded
        drive.step(10.0)
    p = REFERENCE
    # Steady state at 24 V: V = R I + Ke w and Kt I = D w.
    w_ss = 24.0 * p.Kt / (p.R * p.D + p.Kt * p.Ke)
    assert drive.w == pytest.approx(w_ss, rel=1e-3)
    assert drive.i < 10.0  # the voltage, not the current limit, holds it


def test_current_demand_is_clamped_to_the_current_limit() -> None:
    drive = Drive(REFERENCE)
    peak = 0.0
    for _ in range(20):
        drive.step(50.0)
        peak = max(peak, drive.i)
    assert 9.9 < peak <= 10.0 * 1.02  # the PI may overshoot its clamped demand slightly


def test_coulomb_friction_holds_below_breakaway_and_slides_above() -> None:
    tc = 0.01  # N m: 2 % of the rated torque Kt * 10 A
    held = Drive(REFERENCE, coulomb_nm=tc)
    for _ in range(200):
        held.step(0.9 * tc / REFERENCE.Kt)
    assert held.w == 0.0 and held.x == 0.0
    moving = Drive(REFERENCE, coulomb_nm=tc)
    i_d = 1.0
    for _ in range(3000):
        moving.step(i_d)
    w_ss = (REFERENCE.Kt * moving.i - tc) / REFERENCE.D
    assert moving.w == pytest.approx(w_ss, rel=1e-3)


def test_sensor_noise_has_the_requested_levels_and_is_seeded() -> None:
    noise = SensorNoise()
    drive = Drive(REFERENCE, noise=noise, seed=3)
    again = Drive(REFERENCE, noise=noise, seed=3)
    other = Drive(REFERENCE, noise=noise, seed=4)
    err = []
    for _ in range(20000):
        r, r2, r3 = drive.read(), again.read(), other.read()
        assert (r.i, r.w, r.x) == (r2.i, r2.w, r2.x)
        err.append((r.i - drive.i, r.w - drive.w, r.x - drive.x, r3.i - r.i))
        for d in (drive, again, other):
            d.step(0.0)
    e = np.array(err)
    assert_allclose(e[:, :3].std(axis=0), [noise.i, noise.w, noise.x], rtol=0.03)
    assert np.abs(e[:, 3]).max() > 0  # another seed, other noise


def _readings(faults: list[SensorFault], n: int = 600, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Readings and truths over n samples of a moving actuator (a constant current demand)."""
    drive = Drive(REFERENCE, noise=SensorNoise(), faults=faults, seed=seed)
    reads, truths = [], []
    for _ in range(n):
        r = drive.read()
        reads.append((r.t, r.i, r.w, r.x))
        truths.append((drive.i, drive.w, drive.x))
        drive.step(0.5)
    return np.array(reads), np.array(truths)


@pytest.mark.parametrize(("sensor", "col"), [("current", 1), ("velocity", 2), ("position", 3)])
@pytest.mark.parametrize("kind", ["loss", "stuck", "bias", "drift", "gain"])
def test_each_fault_changes_the_reading_as_defined_and_only_while_active(
    sensor: str, col: int, kind: str
) -> None:
    magnitude = {"loss": 0.0, "stuck": 0.0, "bias": 0.3, "drift": 2.0, "gain": 0.5}[kind]
    fault = SensorFault(sensor, kind, start_s=0.2, end_s=0.4, magnitude=magnitude)  # type: ignore[arg-type]
    faulty, _ = _readings([fault])
    healthy, _ = _readings([])
    t = healthy[:, 0]
    on = (t >= 0.2) & (t < 0.4)
    assert_allclose(faulty[~on], healthy[~on], rtol=0, atol=0)  # same seed, same noise elsewhere
    y, y0 = faulty[on, col], healthy[on, col]
    expected = {
        "loss": np.zeros_like(y0),
        "stuck": np.full_like(y0, y0[0]),
        "bias": y0 + 0.3,
        "drift": y0 + 2.0 * (t[on] - 0.2),
        "gain": 0.5 * y0,
    }[kind]
    assert_allclose(y, expected, rtol=1e-12, atol=1e-15)


def test_noise_fault_adds_noise_of_the_given_std_and_leaves_the_base_noise() -> None:
    fault = SensorFault("velocity", "noise", start_s=0.0, end_s=math.inf, magnitude=4.0)
    faulty, _ = _readings([fault], n=20000)
    healthy, _ = _readings([], n=20000)
    extra = faulty[:, 2] - healthy[:, 2]
    assert extra.std() == pytest.approx(4.0, rel=0.03)
    assert_allclose(faulty[:, [1, 3]], healthy[:, [1, 3]], rtol=0, atol=0)


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="rate_hz must be positive"):
        Drive(REFERENCE, rate_hz=0.0)
    with pytest.raises(ValueError, match="coulomb_nm cannot be negative"):
        Drive(REFERENCE, coulomb_nm=-1.0)

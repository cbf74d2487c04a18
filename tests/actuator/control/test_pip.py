"""PIP design and law (actuator.control.pip).

Oracles: scipy's ZOH (``cont2discrete``) for the design model, the requested poles and
``scipy.signal.place_poles`` for the gains, the closed form of a second-order step response for the
predicted overshoot, the positional law for the incremental one, and the definition of anti-windup.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from actuator.control.pip import (
    PipController,
    augmented_model,
    design_pip,
    desired_poles,
    place_poles,
    speed_position_model,
    step_metrics,
)
from actuator.model.params import REFERENCE, Constants, PhysicalParams

OTHER = PhysicalParams(R=2.0, L=3e-3, D=1e-3, J=5e-4, Kt=0.1, Ke=0.1)
OTHER_CONSTANTS = Constants(amplifier_gain=2.0, gear_ratio=5.0, screw_lead_m=0.01)


@pytest.mark.parametrize(("p", "c", "dt"), [(REFERENCE, Constants(), 1e-3), (OTHER, OTHER_CONSTANTS, 5e-4)])
def test_design_model_is_scipys_zoh_of_the_speed_position_equations(
    p: PhysicalParams, c: Constants, dt: float
) -> None:
    Ac = np.array([[-p.D / p.J, 0.0], [c.position_per_rad, 0.0]])
    Bc = np.array([[p.Kt / p.J], [0.0]])
    Ad, Bd, *_ = signal.cont2discrete((Ac, Bc, np.eye(2), np.zeros((2, 1))), dt, method="zoh")
    A, B = speed_position_model(p, c, dt)
    assert_allclose(A, Ad, rtol=1e-12, atol=1e-15)
    assert_allclose(B, Bd[:, 0], rtol=1e-12, atol=0)
    assert A[0, 1] == 0.0 and A[1, 1] == 1.0  # the known row: position integrates speed


@pytest.mark.parametrize(
    ("p", "c", "wn_hz", "zeta", "dt"),
    [
        (REFERENCE, Constants(), 2.0, 0.5, 1e-3),
        (REFERENCE, Constants(), 1.0, 0.3, 1e-3),
        (REFERENCE, Constants(), 5.0, 0.9, 1e-3),
        (REFERENCE, Constants(), 2.0, 1.5, 1e-3),  # over-damped: two real poles
        (OTHER, OTHER_CONSTANTS, 3.0, 0.7, 5e-4),
    ],
)
def test_closed_loop_poles_are_the_requested_ones(
    p: PhysicalParams, c: Constants, wn_hz: float, zeta: float, dt: float
) -> None:
    d = design_pip(p, dt=dt, wn_hz=wn_hz, zeta=zeta, constants=c)
    want = np.sort_complex(desired_poles(wn_hz, zeta, dt))
    got = np.sort_complex(np.linalg.eigvals(d.closed_loop()))
    assert_allclose(got, want, rtol=0, atol=1e-9)
    # The requested poles themselves: exp(sT) of the roots of s^2 + 2 zeta wn s + wn^2 and s = -10 wn.
    wn = 2 * math.pi * wn_hz
    s = np.r_[np.roots([1.0, 2 * zeta * wn, wn**2]), -10 * wn]
    assert_allclose(want, np.sort_complex(np.exp(s * dt)), rtol=1e-12)


@pytest.mark.parametrize(("wn_hz", "zeta"), [(2.0, 0.5), (0.5, 0.2), (8.0, 0.8)])
def test_gains_equal_scipy_place_poles(wn_hz: float, zeta: float) -> None:
    A, B = speed_position_model(REFERENCE, Constants(), 1e-3)
    F, g, _ = augmented_model(A, B)
    poles = desired_poles(wn_hz, zeta, 1e-3)
    ours = place_poles(F, g, poles)
    theirs = signal.place_poles(F, g[:, None], poles).gain_matrix[0]
    assert_allclose(ours, theirs, rtol=1e-7)


def test_uncontrollable_model_is_refused() -> None:
    F = np.eye(3)
    g = np.array([1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="not controllable"):
        place_poles(F, g, desired_poles(2.0, 0.5, 1e-3))


@pytest.mark.parametrize("bad", [{"wn_hz": 0.0}, {"zeta": -0.5}, {"dt": 0.0}])
def test_desired_poles_refuses_non_positive_specifications(bad: dict[str, float]) -> None:
    spec = {"wn_hz": 2.0, "zeta": 0.5, "dt": 1e-3} | bad
    with pytest.raises(ValueError, match="must be positive"):
        desired_poles(**spec)


def test_predicted_overshoot_tends_to_the_second_order_closed_form() -> None:
    # A far third pole and fast sampling leave the dominant pair: overshoot exp(-zeta pi / sqrt(1-zeta^2)).
    zeta = 0.5
    d = design_pip(REFERENCE, dt=1e-4, wn_hz=2.0, zeta=zeta, third_pole_factor=100.0)
    closed_form = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert closed_form == pytest.approx(16.303, abs=1e-3)
    assert d.overshoot_percent == pytest.approx(closed_form, abs=0.1)


def test_default_design_predicts_the_papers_response() -> None:
    d = design_pip(REFERENCE)
    assert d.overshoot_percent == pytest.approx(16.3, abs=2.0)
    t, x = d.step_response(6.0)
    assert step_metrics(t, x, 1.0) == pytest.approx((d.overshoot_percent, d.settling_s))
    assert x[-1] == pytest.approx(1.0, abs=1e-9)  # integral action: no steady-state error


def test_step_metrics_of_a_first_order_response() -> None:
    t = np.arange(0, 10, 1e-4)
    y = 2.0 * (1 - np.exp(-t))
    overshoot, settling = step_metrics(t, y, 2.0)
    assert overshoot == 0.0
    assert settling == pytest.approx(math.log(50.0), abs=2e-4)  # |y/2 - 1| = exp(-t) = 0.02
    assert math.isnan(step_metrics(t[:100], y[:100], 2.0)[1])  # never settles within the record


def _positional(design, w, x, xd):  # type: ignore[no-untyped-def]
    z = 0.0
    out = []
    for wk, xk, dk in zip(w, x, xd, strict=True):
        z += dk - xk
        out.append(-design.k_w * wk - design.k_x * xk + design.k_i * z)
    return np.array(out)


def test_incremental_law_equals_positional_law_when_unsaturated(rng: np.random.Generator) -> None:
    d = design_pip(REFERENCE, current_limit_a=1e9)
    n = 500
    w = np.concatenate([[0.0], rng.normal(0, 50, n - 1)])
    x = np.concatenate([[0.0], rng.normal(0, 1e-3, n - 1)])
    xd = rng.choice([0.0, 1e-3], n)
    law = PipController(d)
    incremental = np.array([law.step(a, b, c) for a, b, c in zip(w, x, xd, strict=True)])
    assert_allclose(incremental, _positional(d, w, x, xd), rtol=1e-9, atol=1e-9)


def test_saturation_causes_no_wind_up() -> None:
    d = design_pip(REFERENCE)  # 10 A limit
    law = PipController(d)
    for _ in range(2000):  # a large error that the limit holds for two seconds
        u = law.step(0.0, 0.0, 0.01)
    assert u == d.current_limit_a and law.demand == d.current_limit_a  # the applied demand is stored
    # The error reverses: the demand leaves the limit at once, by exactly this sample's increment.
    e = -1e-3
    u = law.step(0.0, 0.0, e)
    assert u == pytest.approx(d.current_limit_a + d.k_i * e, rel=1e-12)
    assert u < d.current_limit_a
    # A positional law's integrator would have wound up and kept demanding the limit.
    positional = _positional(d, np.zeros(2001), np.zeros(2001), np.r_[np.full(2000, 0.01), e])
    assert positional[-1] > 100 * d.current_limit_a


def test_retune_is_bumpless() -> None:
    law = PipController(design_pip(REFERENCE))
    for k in range(50):
        law.step(1.0, 1e-5 * k, 1e-3)
    before = law.demand
    law.retune(design_pip(REFERENCE.scaled(J=1.5)))
    # Same readings again: no increment of w or x, only the integral term with the new gain.
    u = law.step(1.0, 1e-5 * 49, 1e-3)
    assert u == pytest.approx(before + law.design.k_i * (1e-3 - 49e-5), rel=1e-12)

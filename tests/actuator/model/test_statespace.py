"""The common model (actuator.model.statespace) against docs/model.md and independent scipy implementations.

Oracles: hand-computed matrix entries of the reference actuator, `scipy.signal.cont2discrete`
(ZOH), `scipy.signal.ss2tf`, `scipy.signal.dlsim`, and round trips (zoh -> inverse_zoh,
continuous -> discrete -> continuous).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from actuator.identification.physics import identifiable_from_physical
from actuator.model.params import REFERENCE, Constants, PhysicalParams
from actuator.model.statespace import (
    DiscreteTF,
    continuous_tf,
    discrete_tf,
    electromechanical_ss,
    identifiable_ss,
    inverse_zoh,
    state_space,
    zoh,
)

OTHER = PhysicalParams(R=2.0, L=3e-3, D=1e-3, J=5e-4, Kt=0.1, Ke=0.1)
UNEQUAL = PhysicalParams(R=0.6, L=0.8e-3, D=2e-4, J=3e-5, Kt=0.03, Ke=0.04)
PARAMETER_SETS = [REFERENCE, OTHER, UNEQUAL]


def test_state_space_matches_the_design_equations_for_the_reference() -> None:
    # Hand-computed: R/L = 1/1.25e-3 = 800, Ke/L = 40, Kt/J = 500, D/J = 3,
    # lead/(2 pi N) = 0.005/(20 pi), Ag/L = 2/1.25e-3 = 1600 with Ag = 2.
    A, B, C = state_space(REFERENCE, Constants(amplifier_gain=2.0, gear_ratio=10.0, screw_lead_m=0.005))
    expected_A = np.array(
        [
            [-800.0, -40.0, 0.0],
            [500.0, -3.0, 0.0],
            [0.0, 0.005 / (20.0 * math.pi), 0.0],
        ]
    )
    assert_allclose(A, expected_A, rtol=1e-14, atol=0.0)
    assert_allclose(B, np.array([[1600.0], [0.0], [0.0]]), rtol=1e-14, atol=0.0)
    assert_allclose(C, np.eye(3), rtol=0, atol=0)


def test_state_space_uses_kt_and_ke_in_their_own_places() -> None:
    # Kt = 0.03 drives the speed equation, Ke = 0.04 the current equation.
    A, _, _ = state_space(UNEQUAL, Constants())
    assert A[1, 0] == pytest.approx(0.03 / 3e-5, rel=1e-14)
    assert A[0, 1] == pytest.approx(-0.04 / 0.8e-3, rel=1e-14)


def test_electromechanical_and_identifiable_ss_equal_the_upper_block() -> None:
    A3, B3, _ = state_space(UNEQUAL, Constants(amplifier_gain=1.5))
    A2, B2 = electromechanical_ss(UNEQUAL, amplifier_gain=1.5)
    Aq, Bq = identifiable_ss(identifiable_from_physical(UNEQUAL), amplifier_gain=1.5)
    assert_allclose(A2, A3[:2, :2], rtol=1e-14)
    assert_allclose(B2, B3[:2], rtol=1e-14)
    assert_allclose(Aq, A2, rtol=1e-13)
    assert_allclose(Bq, B2, rtol=1e-13)


@pytest.mark.parametrize("p", PARAMETER_SETS)
@pytest.mark.parametrize("dt", [1e-3, 5e-4, 1e-2])
def test_zoh_matches_scipy_cont2discrete(p: PhysicalParams, dt: float) -> None:
    A, B, C = state_space(p, Constants())
    Ad, Bd = zoh(A, B, dt)
    Ad_ref, Bd_ref, *_ = signal.cont2discrete((A, B, C, np.zeros((3, 1))), dt, method="zoh")
    assert_allclose(Ad, Ad_ref, rtol=1e-12, atol=1e-12)
    assert_allclose(Bd, Bd_ref, rtol=1e-12, atol=1e-12 * np.abs(Bd_ref).max())


@pytest.mark.parametrize("p", [REFERENCE, OTHER])
@pytest.mark.parametrize("rate_hz", [1000.0, 2000.0])
def test_inverse_zoh_undoes_zoh(p: PhysicalParams, rate_hz: float) -> None:
    dt = 1.0 / rate_hz
    A, B = electromechanical_ss(p)
    Ac, Bc = inverse_zoh(*zoh(A, B, dt), dt)
    assert_allclose(Ac, A, rtol=1e-9, atol=1e-9 * np.abs(A).max())
    assert_allclose(Bc, B, rtol=1e-9, atol=1e-9 * np.abs(B).max())


def test_inverse_zoh_undoes_zoh_with_the_position_integrator() -> None:
    # The 3-state model has an eigenvalue at 0 (Ad at 1, repeated in the augmented matrix):
    # the logarithm takes its general path.
    dt = 1e-3
    A, B, _ = state_space(REFERENCE, Constants())
    Ac, Bc = inverse_zoh(*zoh(A, B, dt), dt)
    assert_allclose(Ac, A, rtol=1e-9, atol=1e-9 * np.abs(A).max())
    assert_allclose(Bc, B, rtol=1e-9, atol=1e-9 * np.abs(B).max())


def test_inverse_zoh_refuses_a_pole_on_the_negative_real_axis() -> None:
    Ad = np.array([[-0.5, 0.0], [0.2, 0.3]])
    Bd = np.array([[1.0], [0.0]])
    with pytest.raises(ValueError, match=r"pole at -0\.5 on the negative real axis"):
        inverse_zoh(Ad, Bd, 1e-3)


@pytest.mark.parametrize("p", PARAMETER_SETS)
def test_continuous_tf_matches_scipy_ss2tf(p: PhysicalParams) -> None:
    A, B = electromechanical_ss(p, amplifier_gain=1.7)
    num, den = signal.ss2tf(A, B, np.eye(2), np.zeros((2, 1)))
    tf = continuous_tf(p, amplifier_gain=1.7)
    assert_allclose(tf.den, den, rtol=1e-12)
    assert_allclose(tf.num_i, num[0, 1:], rtol=1e-12)
    # The speed numerator has no s term: compare against the size of its constant.
    assert_allclose(tf.num_w, num[1, 1:], rtol=1e-12, atol=1e-12 * abs(num[1, 2]))


@pytest.mark.parametrize("p", PARAMETER_SETS)
def test_continuous_tf_matches_the_design_formulas(p: PhysicalParams) -> None:
    # Delta(s) = L J s^2 + (R J + L D) s + (R D + Kt Ke); I/u = Ag (J s + D)/Delta; w/u = Ag Kt/Delta.
    Ag = 2.0
    tf = continuous_tf(p, amplifier_gain=Ag)
    LJ = p.L * p.J
    assert_allclose(tf.den * LJ, [LJ, p.R * p.J + p.L * p.D, p.R * p.D + p.Kt * p.Ke], rtol=1e-13)
    assert_allclose(tf.num_i * LJ, [Ag * p.J, Ag * p.D], rtol=1e-13)
    assert_allclose(tf.num_w * LJ, [0.0, Ag * p.Kt], rtol=1e-13)


@pytest.mark.parametrize("p", PARAMETER_SETS)
def test_discrete_tf_simulation_matches_dlsim_of_the_zoh_model(
    p: PhysicalParams, rng: np.random.Generator
) -> None:
    dt = 1e-3
    A, B = electromechanical_ss(p)
    Ad, Bd, *_ = signal.cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), dt, method="zoh")
    u = rng.standard_normal(800)
    _, y_ref, _ = signal.dlsim((Ad, Bd, np.eye(2), np.zeros((2, 1)), dt), u)
    y = discrete_tf(A, B, dt).simulate(u)
    assert y.shape == (2, u.size)
    for j in range(2):
        scale = np.abs(y_ref[:, j]).max()
        assert_allclose(y[j], y_ref[:, j], rtol=0, atol=1e-10 * scale)


def test_discrete_tf_denominator_is_the_characteristic_polynomial_of_exp_a_dt() -> None:
    dt = 1e-3
    A, B = electromechanical_ss(REFERENCE)
    z = np.exp(np.linalg.eigvals(A) * dt)
    assert_allclose(discrete_tf(A, B, dt).a, np.real(np.poly(z))[1:], rtol=1e-12)


@pytest.mark.parametrize("p", PARAMETER_SETS)
@pytest.mark.parametrize("dt", [1e-3, 5e-4])
def test_to_continuous_round_trips_to_continuous_tf(p: PhysicalParams, dt: float) -> None:
    A, B = electromechanical_ss(p, amplifier_gain=1.3)
    back = discrete_tf(A, B, dt).to_continuous()
    tf = continuous_tf(p, amplifier_gain=1.3)
    assert_allclose(back.den, tf.den, rtol=1e-8)
    assert_allclose(back.num_i, tf.num_i, rtol=1e-8)
    assert_allclose(back.num_w[1], tf.num_w[1], rtol=1e-8)
    assert abs(back.num_w[0]) <= 1e-8 * tf.num_w[1]


def test_discrete_tf_theta_round_trip() -> None:
    A, B = electromechanical_ss(OTHER)
    d = discrete_tf(A, B, 1e-3)
    back = DiscreteTF.from_theta(d.theta, d.dt)
    assert_allclose(back.a, d.a, rtol=0, atol=0)
    assert_allclose(back.b, d.b, rtol=0, atol=0)
    assert d.theta.tolist() == [d.a[0], d.a[1], d.b[0, 0], d.b[0, 1], d.b[1, 0], d.b[1, 1]]


@pytest.mark.parametrize("lam", [0.5, 2.0, 7.3])
def test_scaling_j_d_kt_together_leaves_the_transfer_functions_unchanged(lam: float) -> None:
    # The invariance is why one more relation (Kt = Ke) is needed to fix the mechanical scale.
    scaled = REFERENCE.scaled(J=lam, D=lam, Kt=lam)
    a, b = continuous_tf(REFERENCE), continuous_tf(scaled)
    assert_allclose(b.den, a.den, rtol=1e-12)
    assert_allclose(b.num_i, a.num_i, rtol=1e-12)
    assert_allclose(b.num_w, a.num_w, rtol=1e-12)
    # Only the unscaled set satisfies Kt = Ke.
    assert scaled.Kt != pytest.approx(scaled.Ke, rel=1e-3)
    assert REFERENCE.Kt == REFERENCE.Ke


def test_scaling_only_j_changes_the_transfer_functions() -> None:
    a, b = continuous_tf(REFERENCE), continuous_tf(REFERENCE.scaled(J=2.0))
    assert not np.allclose(a.den, b.den, rtol=1e-3)


@pytest.mark.parametrize(
    "p",
    [REFERENCE, OTHER, PhysicalParams(R=0.1, L=5e-3, D=1e-5, J=1e-4, Kt=0.1, Ke=0.1)],  # the last underdamped
)
@pytest.mark.parametrize("dt", [1e-3, 5e-4])
def test_closed_form_inverse_zoh_of_the_realisation_equals_the_general_one(
    p: PhysicalParams, dt: float
) -> None:
    # Oracle: the eigen-decomposition / scipy logm path of inverse_zoh on the same realisation.
    from actuator.model.statespace import _inverse_zoh_companion

    d = discrete_tf(*electromechanical_ss(p), dt)
    Ad, Bd, _ = d.state_space()
    fast = _inverse_zoh_companion(float(d.a[0]), float(d.a[1]), dt)
    assert fast is not None
    Ac, Bc = inverse_zoh(Ad, Bd, dt)
    assert_allclose(fast[0], Ac, rtol=0, atol=1e-11 * np.abs(Ac).max())
    assert_allclose(fast[1], Bc, rtol=0, atol=1e-10 * np.abs(Bc).max())
    tf, ref = d.to_continuous(), continuous_tf(p)
    assert_allclose(tf.den, ref.den, rtol=1e-9)
    assert_allclose(tf.num_i, ref.num_i, rtol=1e-9)


def test_closed_form_inverse_zoh_leaves_near_repeated_poles_to_the_general_path() -> None:
    from actuator.model.statespace import _inverse_zoh_companion

    assert _inverse_zoh_companion(-2.0 * 0.9, 0.81, 1e-3) is None  # a double pole at 0.9
    with pytest.raises(ValueError, match=r"pole at -0\.5 on the negative real axis"):
        _inverse_zoh_companion(-0.3 + 0.5, -0.5 * 0.3, 1e-3)  # poles 0.3 and -0.5


@pytest.mark.parametrize("a", [(np.nan, 0.5), (-1.5, np.inf), (np.inf, 0.5)])
def test_to_continuous_refuses_non_finite_coefficients(a: tuple[float, float]) -> None:
    # The general path refuses them; the closed form must not return NaN matrices instead.
    d = DiscreteTF(np.array(a), np.array([[1.0, 0.2], [0.1, 0.3]]), 1e-3)
    with pytest.raises((ValueError, np.linalg.LinAlgError)):
        d.to_continuous()


def test_closed_form_inverse_zoh_equals_the_general_one_on_random_poles() -> None:
    # Oracle: inverse_zoh (eigen-decomposition / scipy logm) of the same realisation, seeded draws
    # of real, complex, near-repeated and near-1 poles around the closed form's thresholds: both
    # refuse the same ones, and agree to 1e-9 of the largest entry where the closed form answers.
    from actuator.model.statespace import _inverse_zoh_companion

    rng = np.random.default_rng(7)
    dt, answered = 1e-3, 0
    for trial in range(2000):
        kind = trial % 4
        if kind == 0:
            m1, m2 = rng.uniform(-0.2, 1.5, 2)
        elif kind == 1:
            m1 = rng.uniform(0.01, 1.5) * np.exp(1j * rng.uniform(1e-8, np.pi))
            m2 = np.conj(m1)
        elif kind == 2:
            m1 = rng.uniform(0.01, 1.2)
            m2 = m1 * (1.0 + 10 ** rng.uniform(-5, -1) * rng.choice([-1.0, 1.0]))
        else:
            m1, m2 = 1.0 + 10 ** rng.uniform(-5, -1) * rng.choice([-1.0, 1.0]), rng.uniform(0.01, 0.99)
        a1, a2 = float(np.real(-(m1 + m2))), float(np.real(m1 * m2))
        Ad, Bd = np.array([[-a1, -a2], [1.0, 0.0]]), np.array([[1.0], [0.0]])
        try:
            Ac, Bc = inverse_zoh(Ad, Bd, dt)
        except ValueError:
            with pytest.raises(ValueError):
                _inverse_zoh_companion(a1, a2, dt)
            continue
        fast = _inverse_zoh_companion(a1, a2, dt)
        if fast is None:
            continue
        answered += 1
        assert_allclose(fast[0], Ac, rtol=0, atol=1e-9 * np.abs(Ac).max())
        assert_allclose(fast[1], Bc, rtol=0, atol=1e-9 * np.abs(Bc).max())
    assert answered > 1000

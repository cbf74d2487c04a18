"""The algebraic transform between transfer functions and physical parameters.

Module: actuator.identification.physics.

Oracles: the forward model `continuous_tf` (transform of a known parameter set must give it back),
the closed-form maps of each closure, and their hand-derived Jacobians.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from actuator.identification.physics import (
    Closure,
    identifiable_from_physical,
    identifiable_from_tf,
    numerical_jacobian,
    physical_jacobian,
)
from actuator.model.params import REFERENCE, PhysicalParams
from actuator.model.statespace import continuous_tf

PARAMETER_SETS = [
    REFERENCE,
    PhysicalParams(R=2.0, L=3e-3, D=1e-3, J=5e-4, Kt=0.1, Ke=0.1),
    PhysicalParams(R=0.6, L=0.8e-3, D=2e-4, J=3e-5, Kt=0.03, Ke=0.04),
    PhysicalParams(R=12.0, L=2e-2, D=5e-6, J=2e-6, Kt=0.01, Ke=0.012),
]


@pytest.mark.parametrize("p", PARAMETER_SETS)
@pytest.mark.parametrize("gain", [1.0, 2.5])
def test_identifiable_from_tf_inverts_continuous_tf(p: PhysicalParams, gain: float) -> None:
    q = identifiable_from_tf(continuous_tf(p, amplifier_gain=gain), amplifier_gain=gain)
    assert_allclose(q, identifiable_from_physical(p), rtol=1e-10)


def test_identifiable_from_physical_is_r_l_ke_and_two_ratios() -> None:
    assert_allclose(identifiable_from_physical(REFERENCE), [1.0, 1.25e-3, 0.05, 3.0, 500.0], rtol=1e-15)


@pytest.mark.parametrize("p", [p for p in PARAMETER_SETS if p.Kt == p.Ke])
def test_default_closure_gives_back_p_when_kt_equals_ke(p: PhysicalParams) -> None:
    back = Closure().physical(identifiable_from_tf(continuous_tf(p)))
    assert_allclose(back.as_array(), p.as_array(), rtol=1e-10)


def test_default_closure_is_wrong_by_ke_over_kt_when_kt_differs() -> None:
    # Kt = 0.03, Ke = 0.04: the Kt = Ke closure scales J, D and Kt by Ke/Kt = 4/3.
    p = PARAMETER_SETS[2]
    back = Closure().physical(identifiable_from_physical(p))
    assert_allclose(back.as_array(), p.scaled(J=4 / 3, D=4 / 3, Kt=4 / 3).as_array(), rtol=1e-12)


@pytest.mark.parametrize("p", PARAMETER_SETS)
def test_known_kt_or_j_recovers_every_parameter(p: PhysicalParams) -> None:
    q = identifiable_from_tf(continuous_tf(p))
    for known in ({"Kt": p.Kt}, {"J": p.J}, {"Kt": p.Kt, "Ke": p.Ke}, {"J": p.J, "Ke": p.Ke}):
        back = Closure.from_known(known).physical(q)
        assert_allclose(back.as_array(), p.as_array(), rtol=1e-10, err_msg=str(known))


def test_known_ke_fixes_ke_and_uses_it_for_kt() -> None:
    q = identifiable_from_physical(REFERENCE)
    closure = Closure.from_known({"Ke": 0.06})
    assert closure.fixes_ke
    back = closure.physical(q)
    assert back.Ke == 0.06
    assert back.Kt == 0.06
    # J = Kt / (Kt/J) and D = (D/J) J with the given Kt.
    assert back.J == pytest.approx(0.06 / 500.0, rel=1e-14)
    assert back.D == pytest.approx(3.0 * 0.06 / 500.0, rel=1e-14)
    assert (back.R, back.L) == (REFERENCE.R, REFERENCE.L)


def test_from_known_none_and_empty_are_the_kt_equals_ke_closure() -> None:
    assert Closure.from_known(None) == Closure()
    assert Closure.from_known({}) == Closure()
    assert not Closure().fixes_ke


def test_from_known_rejects_an_unknown_key() -> None:
    with pytest.raises(ValueError, match=r"unsupported key\(s\) \['R'\]"):
        Closure.from_known({"R": 1.0})


@pytest.mark.parametrize("value", [0.0, -0.05, float("nan"), float("inf")])
def test_from_known_rejects_a_non_positive_or_non_finite_value(value: float) -> None:
    with pytest.raises(ValueError, match="Ke must be a positive number"):
        Closure.from_known({"Ke": value})


@pytest.mark.parametrize("value", ["0.05", True, None, [0.05]])
def test_from_known_rejects_a_value_that_is_not_a_number(value: object) -> None:
    with pytest.raises(ValueError, match="Kt must be a positive number"):
        Closure.from_known({"Kt": value})  # type: ignore[dict-item]


def test_describe_names_the_relation_that_fixes_the_mechanical_scale() -> None:
    assert Closure().describe() == "Kt = Ke (assumed)"
    assert Closure.from_known({"Ke": 0.05}).describe() == "Kt = Ke (assumed); Ke known"
    assert Closure.from_known({"Kt": 0.05}).describe() == "Kt known"
    assert Closure.from_known({"J": 1e-4, "Ke": 0.05}).describe() == "J known; Ke known"


def test_a_known_ke_alone_cannot_fix_the_mechanical_scale() -> None:
    # Two motors that differ only in the scale of J, D and Kt have the same identifiable set,
    # so no relation that uses Ke alone can tell them apart: the transform from q is the same.
    p = REFERENCE.with_values(Kt=0.05, Ke=0.045)
    twin = p.scaled(J=0.9, D=0.9, Kt=0.9)  # Kt = Ke = 0.045
    assert_allclose(identifiable_from_physical(p), identifiable_from_physical(twin), rtol=1e-14)
    back = Closure.from_known({"Ke": 0.045}).physical(identifiable_from_physical(p))
    assert_allclose(back.as_array(), twin.as_array(), rtol=1e-12)


def test_from_known_rejects_kt_and_j_together() -> None:
    with pytest.raises(ValueError, match="give Kt or J, not both"):
        Closure.from_known({"Kt": 0.05, "J": 1e-4})


def _analytic_jacobian(q: np.ndarray, closure: Closure) -> np.ndarray:
    """d [R, L, D, J, Kt, Ke] / d [R, L, Ke, beta, gamma], derived by hand for each closure."""
    _, _, Ke, beta, gamma = q
    Jm = np.zeros((6, 5))
    Jm[0, 0] = 1.0  # R
    Jm[1, 1] = 1.0  # L
    if closure.J is not None:
        J = closure.J  # J fixed; Kt = gamma J; D = beta J
        Jm[2, 3] = J
        Jm[4, 4] = J
        if closure.Ke is None:
            Jm[5, 2] = 1.0
        return Jm
    if closure.Kt is not None:
        kt, dkt = closure.Kt, np.zeros(5)
        if closure.Ke is None:
            Jm[5, 2] = 1.0
    elif closure.Ke is not None:
        kt, dkt = closure.Ke, np.zeros(5)
    else:
        kt, dkt = Ke, np.eye(5)[2]
        Jm[5, 2] = 1.0
    # J = kt / gamma, D = beta kt / gamma, Kt = kt.
    Jm[3] = dkt / gamma
    Jm[3, 4] += -kt / gamma**2
    Jm[2] = beta * dkt / gamma
    Jm[2, 3] += kt / gamma
    Jm[2, 4] += -beta * kt / gamma**2
    Jm[4] = dkt
    return Jm


@pytest.mark.parametrize("known", [None, {"Ke": 0.05}, {"Kt": 0.05}, {"J": 1e-4}, {"Ke": 0.04, "J": 2e-4}])
@pytest.mark.parametrize("p", PARAMETER_SETS[:3])
def test_physical_jacobian_matches_the_analytic_derivative(
    p: PhysicalParams, known: dict[str, float] | None
) -> None:
    closure = Closure.from_known(known)
    q = identifiable_from_physical(p)
    expected = _analytic_jacobian(q, closure)
    got = physical_jacobian(q, closure)
    scale = np.abs(expected).max(axis=1, keepdims=True)
    assert got.shape == (6, 5)
    assert np.all(np.abs(got - expected) <= 1e-12 * scale), got - expected
    # And the map itself, by central differences (step 1e-6 relative: rounding ~1e-10).
    numeric = numerical_jacobian(lambda x: np.array(closure.physical(x).as_array()), q)
    assert np.all(np.abs(got - numeric) <= 1e-7 * scale), got - numeric

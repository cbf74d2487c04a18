"""The temperature law, the referral to 20 C and the coefficients fitted from a unit's history."""

from __future__ import annotations

import math

import numpy as np
import pytest

from actuator.identification.analysis import analyze
from actuator.identification.perturbation import run_test
from actuator.model.params import REFERENCE, PhysicalParams
from actuator.model.thermal import (
    ALPHA_COPPER,
    BETA_NDFEB,
    Thermal,
    at_temperature,
    estimate_coefficients,
    refer,
)

P20 = REFERENCE.as_dict()


def test_law_matches_the_materials_swing_over_a_day() -> None:
    # Copper 0.393 %/K and NdFeB -0.12 %/K: over -10..60 C, R swings +-14 % and Kt +-4 % about 25 C.
    cold, hot = at_temperature(P20, -10.0), at_temperature(P20, 60.0)
    assert hot["R"] / cold["R"] == pytest.approx((1 + 40 * ALPHA_COPPER) / (1 - 30 * ALPHA_COPPER), rel=1e-12)
    assert (hot["R"] - cold["R"]) / (hot["R"] + cold["R"]) == pytest.approx(0.14, abs=0.01)
    assert (cold["Kt"] - hot["Kt"]) / (hot["Kt"] + cold["Kt"]) == pytest.approx(0.042, abs=0.003)
    assert hot["Ke"] == hot["Kt"] and hot["L"] == P20["L"] and hot["D"] == P20["D"] and hot["J"] == P20["J"]


def test_refer_inverts_the_law_and_propagates_the_temperature_std() -> None:
    th = Thermal(0.0040, -0.0010)
    at_50 = at_temperature(P20, 50.0, th)
    std = {k: 0.001 * v for k, v in at_50.items()}
    r = refer(at_50, std, 50.0, th, temperature_std_k=2.0)
    for k in P20:
        assert r["parameters"][k] == pytest.approx(P20[k], rel=1e-12)
    f = 1 + 0.004 * 30
    # Closed form of the first-order propagation: (std/f)^2 + (P alpha sT / f^2)^2.
    expect = math.hypot(0.001 * at_50["R"] / f, at_50["R"] * 0.004 * 2.0 / f**2)
    assert r["std"]["R"] == pytest.approx(expect, rel=1e-12)
    assert r["std"]["D"] == pytest.approx(std["D"], rel=1e-12)  # no law for D: only its own std
    assert r["temperature_c"] == 50.0 and r["temperature_std_k"] == 2.0


def test_refer_std_against_monte_carlo() -> None:
    rng = np.random.default_rng(3)
    th = Thermal()
    t_true, st = 55.0, 1.0
    at_t = at_temperature(P20, t_true, th)
    # A test reports R at t_true with 0.3 % noise; the record's temperature is off by N(0, 1 K).
    n = 20000
    r_meas = at_t["R"] * (1 + 0.003 * rng.standard_normal(n))
    t_rec = t_true + st * rng.standard_normal(n)
    referred = r_meas / (1 + th.alpha_R * (t_rec - 20.0))
    predicted = refer({"R": at_t["R"]}, {"R": 0.003 * at_t["R"]}, t_true, th, st)["std"]["R"]
    assert float(np.std(referred)) == pytest.approx(predicted, rel=0.03)
    assert float(np.mean(referred)) == pytest.approx(P20["R"], rel=1e-3)


@pytest.mark.parametrize(
    ("alpha", "beta", "field"),
    [
        (0.01, -0.0012, "alpha_R"),
        (0.001, -0.0012, "alpha_R"),
        (0.004, 0.001, "beta_K"),
        (0.004, -0.01, "beta_K"),
    ],
)
def test_coefficients_outside_their_physical_range_are_refused_with_the_range(
    alpha: float, beta: float, field: str
) -> None:
    with pytest.raises(ValueError, match=rf"{field} must be in \[.*\] 1/K"):
        Thermal(alpha, beta)


def test_non_numbers_and_unknown_coefficients_are_refused() -> None:
    with pytest.raises(ValueError, match="alpha_R must be a finite number"):
        Thermal.from_json({"alpha_R": float("nan")})
    with pytest.raises(ValueError, match="alpha_R must be a finite number"):
        Thermal.from_json({"alpha_R": True})
    with pytest.raises(ValueError, match="unknown coefficient"):
        Thermal.from_json({"gamma": 0.1})
    assert Thermal.from_json(None) == Thermal(ALPHA_COPPER, BETA_NDFEB)


def test_estimate_from_simulated_tests_recovers_the_units_coefficients() -> None:
    # The oracle is the simulation's own law: a unit with an alloyed winding and a weak magnet.
    truth = Thermal(0.0025, -0.0020)
    temps = [-5.0, 10.0, 25.0, 40.0, 55.0]
    params, seen = [], []
    for k, t in enumerate(temps):
        plant = PhysicalParams(**at_temperature(P20, t, truth))
        tr = run_test(plant, seed=100 + k, duration_s=2.0)
        res = analyze(tr.u, tr.i, tr.w, 1000.0)
        assert res.accepted
        params.append(res.parameters)
        seen.append(t)
    est = estimate_coefficients(seen, params)
    a, b = est["alpha_R"], est["beta_K"]
    assert a is not None and b is not None
    assert abs(a.value - truth.alpha_R) < 4 * a.std + 1e-5
    assert abs(b.value - truth.beta_K) < 4 * b.std + 1e-5
    assert a.std < 0.0003 and b.std < 0.0003
    # Both are far from copper and NdFeB (-36 % and +67 %): flagged.
    assert a.far and b.far
    assert a.n_tests == 5 and a.span_k == pytest.approx(60.0)


def test_estimate_needs_enough_tests_over_enough_span() -> None:
    p = [at_temperature(P20, t) for t in (20.0, 22.0, 25.0)]
    assert estimate_coefficients([20.0, 22.0, 25.0], p) == {"alpha_R": None, "beta_K": None}
    assert estimate_coefficients([0.0, 50.0], p[:2]) == {"alpha_R": None, "beta_K": None}
    # Tests without a temperature are left out.
    est = estimate_coefficients([0.0, None, 30.0, 60.0], [at_temperature(P20, t) for t in (0, 10, 30, 60)])
    assert est["alpha_R"] is not None and est["alpha_R"].n_tests == 3
    assert not est["alpha_R"].far

"""Like units: a model's distribution, robust z-scores, outliers and the fleet baseline."""

from __future__ import annotations

import numpy as np
import pytest

from actuator.health import TestEstimate, assess_series
from actuator.health.like_units import (
    MIN_UNITS,
    OUTLIER_Z,
    distribution,
    fleet_baseline,
    outliers,
    robust_z,
    unit_value,
)
from actuator.model.params import REFERENCE

P20 = REFERENCE.as_dict()


def _units(n: int, seed: int, spread: float = 0.03) -> list[dict[str, float]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        f = 1 + spread * rng.standard_normal(5)
        out.append(
            {
                "R": P20["R"] * f[0],
                "L": P20["L"] * f[1],
                "D": P20["D"] * f[2],
                "J": P20["J"] * f[3],
                "Kt": P20["Kt"] * f[4],
                "Ke": P20["Ke"] * f[4],
            }
        )
    return out


def test_robust_scale_estimates_the_spread_and_resists_a_bad_unit() -> None:
    units = _units(400, 1)
    d = distribution(units)
    assert d["D"].scale / d["D"].median == pytest.approx(0.03, rel=0.12)
    bad = [*units[:19], {**units[19], "D": P20["D"] * 3.0}]
    clean, dirty = distribution(units[:20]), distribution(bad)
    # One unit at +200 % moves the robust scale by little; a plain std would triple.
    assert dirty["D"].scale == pytest.approx(clean["D"].scale, rel=0.35)
    assert float(np.std([u["D"] for u in bad])) > 3 * clean["D"].scale


def test_z_score_is_the_closed_form() -> None:
    d = distribution([{"R": r} for r in (0.97, 0.99, 1.0, 1.01, 1.03)])
    # Qn: the pairwise distances sorted are 0.01, 0.01, 0.02, ...; h = 3, k = 3 -> 2.2219 x 0.02.
    assert d["R"].median == 1.0
    assert d["R"].scale == pytest.approx(2.2219 * 0.02, rel=1e-9)
    assert robust_z({"R": 1.1}, d)["R"] == pytest.approx(0.1 / (2.2219 * 0.02), rel=1e-9)


def test_a_worn_unit_is_an_outlier_and_healthy_ones_are_not() -> None:
    healthy = _units(20, 2)
    d = distribution(healthy)
    assert not any(outliers(u, d) for u in healthy)
    worn = {**_units(1, 3)[0]}
    worn["D"] *= 1.4
    d2 = distribution([*healthy, worn])
    assert outliers(worn, d2) == ["D"]
    assert abs(robust_z(worn, d2)["D"]) > 2 * OUTLIER_Z


def test_too_few_units_flag_nothing() -> None:
    few = _units(MIN_UNITS - 1, 4)
    worn = {**few[0], "D": few[0]["D"] * 2}
    assert outliers(worn, distribution([*few[1:], worn])) == []  # MIN_UNITS - 1 units
    assert outliers(worn, distribution([*few, worn])) == ["D"]  # MIN_UNITS units
    assert fleet_baseline(distribution(few)) is None


def test_unit_value_is_the_median_of_its_last_tests() -> None:
    tests = [{"R": r} for r in (5.0, 1.0, 1.2, 0.9, 1.1, 1.0)]
    assert unit_value(tests, last=5) == {"R": 1.0}
    assert unit_value([]) == {}


def test_fleet_baseline_judges_a_new_unit_from_its_first_tests() -> None:
    healthy = _units(20, 5)
    base = fleet_baseline(distribution(healthy))
    assert base is not None and base.n == 1
    rng = np.random.default_rng(6)

    def tests(factor_d: float) -> list[TestEstimate]:
        unit = _units(1, 7)[0]
        out = []
        for k in range(3):
            p = {q: v * (1 + 0.003 * rng.standard_normal()) for q, v in unit.items()}
            p["D"] *= factor_d
            out.append(TestEstimate(f"t{k}", 86400.0 * k, p, {q: 0.003 * v for q, v in p.items()}))
        return out

    worn = assess_series(tests(1.4), None, base)
    assert worn.points[0].status != "ok" and "D" in worn.points[0].blame
    fine = assess_series(tests(1.0), None, base)
    assert all(pt.status == "ok" for pt in fine.points)

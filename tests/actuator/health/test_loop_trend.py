"""actuator.health.loop_trend: the baseline rule, the CUSUM levels and the scales, on synthetic
series whose truth is known (seeded normal scatter about set values)."""

from __future__ import annotations

import numpy as np
import pytest

from actuator.health import LOOP_MONITORED, LoopThresholds, assess_loop_series

TRUE = {"mass_kg": 15791.0, "viscous_Ns_per_m": 47374.0, "coulomb_N": 0.0, "offset_N": 0.0}
STD = {"mass_kg": 0.5, "viscous_Ns_per_m": 2.5, "coulomb_N": 0.03, "offset_N": 0.001}


def series(n: int, seed: int, **factor: float) -> tuple[list[dict[str, float]], list[dict[str, float]]]:
    rng = np.random.default_rng(seed)
    est = []
    for _ in range(n):
        est.append({k: TRUE[k] * factor.get(k, 1.0) + STD[k] * rng.standard_normal() for k in TRUE})
    return est, [dict(STD) for _ in range(n)]


def test_a_healthy_series_stays_ok_and_the_baseline_is_its_first_five() -> None:
    for seed in range(20):
        est, std = series(30, seed)
        baseline, points = assess_loop_series(est, std)
        assert baseline is not None and baseline.n == 5
        assert baseline.parameters["mass_kg"] == pytest.approx(np.mean([e["mass_kg"] for e in est[:5]]))
        # the spread is never below the tests' own std (five numbers can agree by chance)
        assert all(baseline.std[k] >= STD[k] * (1 - 1e-12) for k in TRUE)
        assert [p.in_baseline for p in points] == [True] * 5 + [False] * 25
        assert all(p.level == "ok" for p in points), seed


def test_a_friction_rise_past_the_alarm_threshold_is_an_alarm_and_a_small_one_a_watch() -> None:
    est, std = series(5, 1)
    worn, worn_std = series(3, 2, viscous_Ns_per_m=1.3)  # +30 %: past the 20 % alarm
    _, points = assess_loop_series(est + worn, std + worn_std)
    assert points[-1].levels == {"mass_kg": "ok", "viscous_Ns_per_m": "alarm", "coulomb_N": "ok"}
    assert points[-1].change_pct["viscous_Ns_per_m"] == pytest.approx(30.0, abs=0.1)
    mild, mild_std = series(3, 3, viscous_Ns_per_m=1.15)  # +15 %: past watch, below alarm
    _, points = assess_loop_series(est + mild, std + mild_std)
    assert points[-1].levels["viscous_Ns_per_m"] == "watch" and points[-1].level == "watch"


def test_coulomb_friction_and_offset_are_judged_on_the_friction_scale() -> None:
    est, std = series(5, 4)
    # a Coulomb friction of 95 N appears where there was none: 20 % of Fv x 10 mm/s (474 N)
    worn = [dict(e, coulomb_N=95.0) for e in series(2, 5)[0]]
    _, points = assess_loop_series(est + worn, std + std[:2])
    assert points[-1].change_pct["coulomb_N"] == pytest.approx(100 * 95.0 / 473.74, rel=1e-3)
    assert points[-1].levels["coulomb_N"] == "alarm"
    # the offset is reported, never judged
    moved = [dict(e, offset_N=1e3) for e in series(2, 6)[0]]
    _, points = assess_loop_series(est + moved, std + std[:2])
    assert "offset_N" not in points[-1].levels and points[-1].level == "ok"
    assert points[-1].change_pct["offset_N"] > 100


def test_too_few_tests_have_no_baseline_and_bad_thresholds_are_refused() -> None:
    est, std = series(4, 7)
    baseline, points = assess_loop_series(est, std)
    assert baseline is None and all(p.in_baseline and p.level == "ok" for p in points)
    with pytest.raises(ValueError, match="mass_kg: need 0 < watch_pct < alarm_pct"):
        LoopThresholds(watch_pct={"mass_kg": 30.0, "viscous_Ns_per_m": 10.0, "coulomb_N": 10.0})
    assert LOOP_MONITORED == ("mass_kg", "viscous_Ns_per_m", "coulomb_N")

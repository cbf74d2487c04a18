"""Health statistics (actuator.health): time to alarm and the forecast of every parameter.

Oracles: a linear ramp's crossing time worked out by hand (and the delta method's interval), and
the truth of seeded synthetic series (coverage of the 99 % interval over many seeds).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from actuator.health import FORECAST_STATES, TestEstimate, Thresholds, assess_series, project_time_to_alarm
from tests.actuator.health.estimates import DAY, REL_STD, T0, _estimate, _healthy, _series

# --- time to alarm -------------------------------------------------------------------------------


def _delta_width_days(std_pct: float) -> float:
    """99 % interval width of the crossing of the ramp below, by the delta method [days].

    Ten equally weighted tests at days 0..9 (mean 4.5, Sxx = 82.5 day^2), slope 1 %/day,
    threshold 20 %: theta = 15.5 days from the mean time, var = (std^2 / 10 + theta^2 std^2 /
    Sxx) / slope^2, and Student's t on 8 degrees of freedom (0.995 quantile 3.3554).
    """
    return 2.0 * 3.3554 * math.sqrt(std_pct**2 / 10.0 + 15.5**2 * std_pct**2 / 82.5)


def test_time_to_alarm_of_a_linear_ramp_by_hand() -> None:
    # Exactly linear: 1 %/day from 0 at day 0, alarm 20 %; the last test is at day 9, so the
    # line reaches 20 % 11 days later; the interval is the delta method's (Fieller's differs by
    # q^2 var(b) / b^2 = 1e-5 here).
    t = T0 + DAY * np.arange(10)
    pr = project_time_to_alarm(t, np.arange(10.0), np.full(10, 0.01), 20.0, parameter="D")
    assert pr is not None
    assert pr.seconds == pytest.approx(11 * DAY, rel=1e-6)
    assert pr.slope_pct_per_s == pytest.approx(1.0 / DAY, rel=1e-9)
    assert pr.low_s < pr.seconds < pr.high_s
    assert (pr.high_s - pr.low_s) / DAY == pytest.approx(_delta_width_days(0.01), rel=1e-3)
    assert pr.threshold_pct == 20.0 and pr.n_tests == 10
    down = project_time_to_alarm(t, -np.arange(10.0), np.full(10, 0.01), 20.0)
    assert down is not None and down.threshold_pct == -20.0
    assert down.seconds == pytest.approx(11 * DAY, rel=1e-6)


def test_time_to_alarm_of_a_noisy_ramp_covers_the_truth() -> None:
    # 1 %/day with 0.5 % noise, last of 10 tests at day 9: truth 11 days. The 99 % interval must
    # hold the truth in at least 97 % of 400 seeded ramps (3.5 binomial std below 99 %).
    rng = np.random.default_rng(5)
    t = T0 + DAY * np.arange(10)
    covered, widths = 0, []
    for _ in range(400):
        y = np.arange(10.0) + 0.5 * rng.standard_normal(10)
        pr = project_time_to_alarm(t, y, np.full(10, 0.5), 20.0)
        assert pr is not None
        covered += pr.low_s <= 11 * DAY <= pr.high_s
        widths.append((pr.high_s - pr.low_s) / DAY)
    assert covered >= 0.97 * 400
    # Not wider than it needs to be: the delta method's width, a little more where the scatter
    # happened to exceed the std (the reduced chi-square scales the variances up, never down).
    assert 0.95 <= np.median(widths) / _delta_width_days(0.5) <= 1.3


def test_time_to_alarm_through_the_series(rng: np.random.Generator) -> None:
    # D climbs 1 %/day from day 5 on, std 0.35 %; the last of 15 tests (day 14) reads about 9 %,
    # so +20 % is about 11 days ahead.
    health = assess_series(_series(15, lambda i: {"D": 1.0 + 0.01 * max(0, i - 5)}, rng))
    assert health.status == "ok"
    pr = health.time_to_alarm
    assert pr is not None and pr.parameter == "D"
    assert pr.low_s <= 11 * DAY <= pr.high_s
    assert set(health.projections) == {"D"}


def test_no_projection_on_flat_noisy_series() -> None:
    rng = np.random.default_rng(2)
    health = assess_series(_series(40, _healthy, rng))
    assert health.time_to_alarm is None and health.projections == {}
    # Over many flat series, a trend is found at most about as often as the 99 % level allows.
    found = sum(len(assess_series(_series(15, _healthy, rng)).projections) for _ in range(300))
    assert found <= 0.03 * 300 * 6


def test_no_projection_without_enough_tests_or_spread_in_time() -> None:
    assert project_time_to_alarm([T0, T0 + DAY], [0.0, 5.0], [0.1, 0.1], 20.0) is None
    assert project_time_to_alarm([T0] * 4, [0.0, 1.0, 2.0, 3.0], [0.1] * 4, 20.0) is None


def test_projection_is_zero_once_the_line_has_crossed() -> None:
    t = T0 + DAY * np.arange(6)
    pr = project_time_to_alarm(t, 18.0 + np.arange(6.0), np.full(6, 0.1), 20.0)
    assert pr is not None and pr.seconds == 0.0 and pr.low_s == 0.0


# --- forecasts: an answer for every parameter --------------------------------------------------


def test_forecast_says_why_there_is_no_estimate(rng: np.random.Generator) -> None:
    # No baseline yet: three tests of five.
    early = assess_series(_series(3, _healthy, rng))
    assert early.forecast.state == "no_baseline" and early.forecasts == {}
    # Two tests after the baseline: too few for a line (trend_min_tests = 4).
    few = assess_series(_series(7, _healthy, rng))
    assert {f.state for f in few.forecasts.values()} == {"too_few_tests"}
    assert few.forecasts["D"].reason == "2 of 4 tests since the baseline"
    # Flat and noisy: no significant trend, and it says after how many tests.
    flat = assess_series(_series(25, _healthy, rng))
    assert flat.time_to_alarm is None
    assert flat.forecast.state == "not_significant"
    assert flat.forecast.reason == "trend not significant after 20 tests"
    assert all(f.slope_pct_per_s is not None for f in flat.forecasts.values())
    # Friction 30 % up (alarm threshold 20 %): at alarm, and the actuator's forecast says so.
    stepped = assess_series(_series(12, lambda i: {"D": 1.3} if i >= 5 else {}, rng))
    assert stepped.forecasts["D"].state == "alarm"
    assert stepped.forecast.state == "alarm" and stepped.forecast.parameter == "D"
    assert stepped.forecast.reason == "D is at alarm"
    assert set(FORECAST_STATES) >= {f.state for f in stepped.forecasts.values()}


def test_forecast_of_a_parameter_heading_back_is_improving(rng: np.random.Generator) -> None:
    # D jumps to +16 % after the baseline and then falls 0.5 %/day to +6 %: the line heads for
    # zero, not for -20 %, so there is no time to alarm, and the reason is that it improves.
    series = _series(26, lambda i: {"D": 1.16 - 0.005 * (i - 5)} if i >= 5 else {}, rng)
    health = assess_series(series)
    d = health.forecasts["D"]
    assert d.state == "improving" and d.projection is None
    assert d.slope_pct_per_s is not None
    assert d.slope_pct_per_s * DAY == pytest.approx(-0.5, abs=0.05)
    assert "D" not in health.projections


def _drift_series(rng: np.random.Generator, n: int) -> list[TestEstimate]:
    """The demo's EMA-0012: friction +0.3 %/day of age, tested twice a day of age, with a scatter
    of 0.4 % (half a day apart on the time axis)."""
    rel = {**REL_STD, "D": 0.004}
    out = []
    for i in range(n):
        e = _estimate(i, {"D": 1.0 + 0.003 * 0.5 * i}, rng, rel)
        out.append(dataclasses.replace(e, time_s=T0 + 0.5 * DAY * i))
    return out


def test_forecast_of_a_slow_drift_stays_and_covers_the_truth() -> None:
    # Oracle: D = D0 (1 + 0.003 age), age = 0.5 i days. The baseline is the mean of tests 0-4
    # (age 1 day on average), so the change reaches +20 % when 1 + 0.003 age = 1.2 (1.003), at
    # age 67.9 days. After the window is full (test 35), every test must have an estimate whose
    # 99 % interval holds the truth; over 20 seeded series, at least 97 % of them do.
    alarm_age = (1.2 * 1.003 - 1.0) / 0.003
    covered = total = 0
    missing_old_window = 0
    for seed in range(20):
        series = _drift_series(np.random.default_rng(100 + seed), 110)
        for n in range(40, 110, 10):
            h = assess_series(series[:n])
            d = h.forecasts["D"]
            if d.state == "alarm":
                continue
            assert d.state == "estimate", (seed, n, d.reason)
            assert d.projection is not None
            truth_s = (alarm_age - 0.5 * (n - 1)) * DAY
            covered += d.projection.low_s <= max(truth_s, 0.0) <= d.projection.high_s
            total += 1
            old = assess_series(series[:n], Thresholds(trend_window=10))
            missing_old_window += (
                old.forecasts["D"].state != "estimate" and old.forecasts["D"].state != "alarm"
            )
    assert total >= 100
    assert covered >= 0.97 * total
    # The cause of the forecast that came and went: a 10-test window leaves this drift without
    # an estimate at a good share of the tests.
    assert missing_old_window >= 0.2 * total


def test_forecast_json_carries_the_interval(rng: np.random.Generator) -> None:
    health = assess_series(_series(15, lambda i: {"D": 1.0 + 0.01 * max(0, i - 5)}, rng))
    assert health.forecast.state == "estimate" and health.forecast.parameter == "D"
    assert health.forecast.projection == health.time_to_alarm
    j = health.forecast.to_json()
    assert health.time_to_alarm is not None
    assert j["seconds"] == health.time_to_alarm.seconds and j["low_s"] <= j["seconds"] <= j["high_s"]
    assert j["slope_pct_per_day"] == pytest.approx(1.0, abs=0.15)
    none = health.forecasts["R"].to_json()
    assert none["state"] == "not_significant" and none["seconds"] is None
    json.dumps(j, allow_nan=False)

"""Health statistics (actuator.health): the CUSUM levels and their run lengths.

Oracles: a CUSUM sequence worked out by hand on a 3-4-5 uncertainty triangle, the published
average run lengths of the one-sided CUSUM (Brook & Evans 1972; Montgomery's tables), and seeded
Monte Carlo for the false-alarm design.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from actuator.health import (
    DEFAULT_WATCH_PCT,
    Baseline,
    DetectorState,
    Thresholds,
    assess_series,
    assess_test,
    cusum_arl,
    cusum_update,
    false_signal_rate,
)
from actuator.model.params import PARAMETER_NAMES
from tests.actuator.health.estimates import NOMINAL, TRIANGLE, _healthy, _series, _test_at

# --- the CUSUM, by hand ----------------------------------------------------------------------------


def test_cusum_update_by_hand() -> None:
    # k = 0.5, h = 5: increments are clip(x, +-5.5) - 0.5, the statistic lives in [0, 10].
    s, got = 0.0, []
    for x in (1.0, 2.0, 0.0, -3.0, 6.0, 10.0, -20.0):
        s = cusum_update(s, x, 0.5, 5.0)
        got.append(s)
    assert got == pytest.approx([0.5, 2.0, 1.5, 0.0, 5.0, 10.0, 4.0], abs=1e-12)


def test_levels_follow_the_threshold_cusums_by_hand() -> None:
    # u = 5 %, watch 10 %, alarm 20 % on D, k = 0.5, h = 5:
    #   change       0  12.5  15  10  40   35   0    0
    #   x up_watch  -2   0.5   1   0   6    5  -2   -2   -> S 0 0 0.5 0 5 9.5 7 4.5
    #   x up_alarm  -4  -1.5  -1  -2   4    3  -4   -4   -> S 0 0 0   0 3.5 6 1.5 0
    changes = [0.0, 12.5, 15.0, 10.0, 40.0, 35.0, 0.0, 0.0]
    state, up_watch, up_alarm, levels = DetectorState.initial(), [], [], []
    for i, c in enumerate(changes):
        point, state = assess_test(_test_at(i, {"D": c}), TRIANGLE, state)
        d = point.parameters["D"]
        up_watch.append(d.cusum["up_watch"])
        up_alarm.append(d.cusum["up_alarm"])
        levels.append(d.level)
        assert d.cusum["down_watch"] == 0.0 and d.cusum["down_alarm"] == 0.0
    assert up_watch == pytest.approx([0, 0, 0.5, 0, 5, 9.5, 7, 4.5], abs=1e-9)
    assert up_alarm == pytest.approx([0, 0, 0, 0, 3.5, 6, 1.5, 0], abs=1e-9)
    assert levels == ["ok", "ok", "ok", "ok", "watch", "alarm", "watch", "ok"]


def test_a_fall_past_the_threshold_raises_the_level_too() -> None:
    # Kt: watch 3 %, alarm 6 %; a -40 % change is (40 - 6) / 5 = 6.8 u past the alarm threshold.
    point, _ = assess_test(_test_at(1, {"Kt": -40.0, "Ke": -40.0}), TRIANGLE, DetectorState.initial())
    assert point.parameters["Kt"].level == "alarm"
    assert point.parameters["Kt"].cusum["down_alarm"] == pytest.approx(5.0, abs=1e-9)
    assert point.status == "alarm"


def test_noise_does_not_raise_a_level_and_one_wild_test_does_not_stick() -> None:
    # A test 15 % up but with a 30 % std says little: (15 - 10) / 30 < k, nothing accumulates.
    noisy, _ = assess_test(_test_at(1, {"D": 15.0}, std_rel=0.30), TRIANGLE, DetectorState.initial())
    assert noisy.parameters["D"].level == "ok" and noisy.parameters["D"].cusum["up_watch"] == 0.0
    # One wild but precise test raises the level by itself; the next normal test clears it.
    wild, state = assess_test(_test_at(1, {"D": 300.0}), TRIANGLE, DetectorState.initial())
    assert wild.parameters["D"].level == "alarm"
    after, _ = assess_test(_test_at(2, {"D": 0.0}), TRIANGLE, state)
    assert after.parameters["D"].level == "ok" and after.status == "ok"


# --- run lengths: the design numbers ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("k", "h", "shift", "published"),
    [
        (0.5, 4.0, 0.0, 336.0),  # Brook & Evans 1972 / Montgomery, one-sided
        (0.5, 5.0, 0.0, 930.0),
        (0.5, 4.0, 1.0, 8.38),
        (0.5, 5.0, 1.0, 10.4),
    ],
)
def test_cusum_arl_matches_the_published_values(k: float, h: float, shift: float, published: float) -> None:
    assert cusum_arl(k, h, shift) == pytest.approx(published, rel=0.005)


def test_false_signal_rates_of_the_design() -> None:
    # The figures of the module docstring (k = 0.5, h = 5).
    assert 1.0 / false_signal_rate(0.5, 5.0) == pytest.approx(cusum_arl(0.5, 5.0), rel=1e-12)
    assert 1.0 / false_signal_rate(0.5, 5.0, 0.0, n_baseline=5) == pytest.approx(130.0, rel=0.01)
    assert 1.0 / false_signal_rate(0.5, 5.0, 1.0) == pytest.approx(2.0e7, rel=0.01)
    assert 1.0 / false_signal_rate(0.5, 5.0, 1.0, n_baseline=5) == pytest.approx(4.07e4, rel=0.01)
    assert 1.0 / false_signal_rate(0.5, 5.0, 2.0, n_baseline=5) == pytest.approx(4.78e8, rel=0.01)
    # A long baseline is nearly exact: the average tends to the exact-baseline rate.
    assert false_signal_rate(0.5, 5.0, 0.0, n_baseline=10**6) == pytest.approx(1.0 / 930.9, rel=0.01)


def test_baseline_averaged_rate_matches_monte_carlo() -> None:
    # Small h (3) so that signals are frequent: 600 actuators with 5-test baselines, the true
    # change on the watch threshold of D, 60 tests each; a detector restarts after each signal,
    # so the signals per test estimate the averaged rate. Tolerance: 4 standard errors over
    # actuators (their rates differ with their baselines). The exact-baseline rate is half as
    # large, and must be told apart.
    th = Thresholds(cusum_h=3.0)
    rng = np.random.default_rng(13)
    rates = []
    for _ in range(600):
        base_err = rng.standard_normal() / math.sqrt(5.0)  # mean of 5 tests, in test std
        baseline = Baseline(dict(NOMINAL), {p: 0.01 * v for p, v in NOMINAL.items()}, n=5)
        baseline.parameters["D"] = NOMINAL["D"] * (1.0 + 0.01 * base_err)
        state, signals = DetectorState.initial(), 0
        for i in range(60):
            # True D on its watch threshold relative to the true nominal; test std 1 %.
            d_true = NOMINAL["D"] * (1.0 + th.watch_pct["D"] / 100.0)
            test = _test_at(i, {}, std_rel=0.01)
            test.parameters["D"] = d_true + 0.01 * NOMINAL["D"] * rng.standard_normal()
            point, state = assess_test(test, baseline, state, th)
            if point.parameters["D"].level != "ok":
                signals += 1
                state = DetectorState.initial()
        rates.append(signals / 60.0)
    expected = false_signal_rate(0.5, 3.0, 0.0, n_baseline=5)
    se = np.std(rates) / math.sqrt(len(rates))
    assert abs(np.mean(rates) - expected) < 4.0 * se + 0.02 * expected, (np.mean(rates), expected, se)
    assert abs(np.mean(rates) - false_signal_rate(0.5, 3.0)) > 4.0 * se


def test_detector_run_length_at_the_threshold_matches_the_design_by_monte_carlo() -> None:
    # A parameter truly on its watch threshold, exact baseline (n huge), k = 0.5 and a small
    # h = 2 so that runs are short: the mean run length to the first watch must be the ARL the
    # integral equation gives, within 4 standard errors.
    th = Thresholds(cusum_h=2.0)
    arl = cusum_arl(0.5, 2.0)
    exact = Baseline(dict(NOMINAL), {p: 0.01 * v for p, v in NOMINAL.items()}, n=10**12)
    rng = np.random.default_rng(7)
    runs = []
    for _ in range(1500):
        state, n = DetectorState.initial(), 0
        while True:
            n += 1
            change = th.watch_pct["D"] + 1.0 * rng.standard_normal()  # u = 1 % of nominal
            point, state = assess_test(_test_at(n, {"D": change}, std_rel=0.01), exact, state, th)
            if point.parameters["D"].level != "ok":
                break
        runs.append(n)
    se = np.std(runs) / math.sqrt(len(runs))
    assert abs(np.mean(runs) - arl) < 4.0 * se, (np.mean(runs), arl, se)


def test_noisy_fleet_raises_no_false_alarm_and_still_catches_a_step() -> None:
    # Every test's std is a third of the watch threshold (about ten times the reference noise):
    # a single-test rule "|change| > watch" would flag about 0.3 % of tests per parameter and
    # direction here, some 30 tests per 1,000. The design puts every healthy parameter 2.7 u below
    # its threshold, where the false-signal ARL is above 1e8: expect none in 10,000 tests.
    rel = {p: DEFAULT_WATCH_PCT[p] / 300.0 for p in PARAMETER_NAMES}
    rng = np.random.default_rng(11)
    flagged = assessed = 0
    for _ in range(200):
        health = assess_series(_series(55, _healthy, rng, rel))
        for pt in health.points:
            if not pt.in_baseline:
                assessed += 1
                flagged += pt.status != "ok"
    assert assessed == 200 * 50
    assert flagged == 0
    # The same noise, D up 3 x its watch threshold after the baseline: flagged within 3 tests.
    for _ in range(20):
        health = assess_series(_series(8, lambda i: {"D": 1.3} if i >= 5 else {}, rng, rel))
        assert any(pt.status != "ok" for pt in health.points[5:8])

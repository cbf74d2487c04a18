"""Health statistics (actuator.health): baseline, changes, CUSUM levels, blame, time to alarm.

Oracles: numbers worked out by hand (a baseline of known numbers; a CUSUM sequence on a 3-4-5
uncertainty triangle), the published average run lengths of the one-sided CUSUM (Brook & Evans
1972; Montgomery's tables), the truth of seeded synthetic series (a linear ramp's crossing time,
the fault injected), and seeded Monte Carlo for the false-alarm design. Estimates here are drawn
directly from Gaussians around known values: the simulator's own calibration is checked in
tests/actuator/identification/test_analysis.py, and bench/health.py runs the whole chain.
"""

from __future__ import annotations

import dataclasses
import json
import math
import random
from collections.abc import Callable, Mapping

import numpy as np
import pytest

from actuator.health import (
    DEFAULT_ALARM_PCT,
    DEFAULT_WATCH_PCT,
    FORECAST_STATES,
    Baseline,
    DetectorState,
    TestEstimate,
    Thresholds,
    assess_series,
    assess_test,
    cusum_arl,
    cusum_update,
    false_signal_rate,
    form_baseline,
    project_time_to_alarm,
)
from actuator.model.params import PARAMETER_NAMES, REFERENCE

DAY = 86400.0
T0 = 1.8e9  # an epoch time in 2027 [s]
NOMINAL = REFERENCE.as_dict()
# Relative std of one test, about the reference actuator's (bench/estimation.py).
REL_STD = {"R": 0.0005, "L": 0.0012, "D": 0.0035, "J": 0.002, "Kt": 0.0007, "Ke": 0.0007}


def _estimate(
    i: int,
    factors: Mapping[str, float],
    rng: np.random.Generator,
    rel_std: Mapping[str, float] = REL_STD,
) -> TestEstimate:
    """Test number ``i`` (one a day): nominal x factors, Gaussian noise of ``rel_std``.

    Kt and Ke share one draw: they are one estimate under the Kt = Ke closure.
    """
    k = rng.standard_normal()
    values = {}
    for p in PARAMETER_NAMES:
        e = k if p in ("Kt", "Ke") else rng.standard_normal()
        values[p] = NOMINAL[p] * factors.get(p, 1.0) * (1.0 + rel_std[p] * e)
    std = {p: NOMINAL[p] * rel_std[p] for p in PARAMETER_NAMES}
    return TestEstimate(f"t{i:03d}", T0 + i * DAY, values, std)


def _series(
    n: int,
    fault: Callable[[int], Mapping[str, float]],
    rng: np.random.Generator,
    rel_std: Mapping[str, float] = REL_STD,
) -> list[TestEstimate]:
    return [_estimate(i, fault(i), rng, rel_std) for i in range(n)]


def _healthy(_: int) -> dict[str, float]:
    return {}


# --- baseline ------------------------------------------------------------------------------------


def test_baseline_of_known_numbers() -> None:
    # D: 1..5 with reported std 1 -> mean 3, sample std sqrt(2.5) = 1.5811 > rms 1.
    # R: the same numbers, reported std 1,1,1,1,7 -> rms sqrt(53/5) = 3.2558 wins.
    values = [1.0, 2.0, 3.0, 4.0, 5.0]
    estimates = [{p: v for p in PARAMETER_NAMES} for v in values]
    stds = [{**dict.fromkeys(PARAMETER_NAMES, 1.0), "R": r} for r in (1.0, 1.0, 1.0, 1.0, 7.0)]
    b = form_baseline(estimates, stds, since="2027-01-15T00:00:00Z", test_ids=["a", "b", "c", "d", "e"])
    assert b.n == 5
    assert b.parameters["D"] == pytest.approx(3.0, abs=1e-12)
    assert b.std["D"] == pytest.approx(math.sqrt(2.5), rel=1e-12)
    assert b.std["R"] == pytest.approx(math.sqrt(53.0 / 5.0), rel=1e-12)
    assert b.mean_std()["D"] == pytest.approx(math.sqrt(2.5) / math.sqrt(5.0), rel=1e-12)
    assert b.since == "2027-01-15T00:00:00Z"
    assert b.test_ids == ["a", "b", "c", "d", "e"]
    assert Baseline.from_json(json.loads(json.dumps(b.to_json()))) == b


def test_baseline_spread_never_below_the_reported_std() -> None:
    # Five identical estimates have no scatter at all; the spread is still their reported std.
    b = form_baseline([NOMINAL] * 5, [{p: 0.01 * NOMINAL[p] for p in NOMINAL}] * 5)
    assert all(b.std[p] == pytest.approx(0.01 * NOMINAL[p], rel=1e-12) for p in NOMINAL)
    one = form_baseline([NOMINAL], [{p: 0.02 * NOMINAL[p] for p in NOMINAL}])
    assert one.n == 1 and one.std["D"] == pytest.approx(0.02 * NOMINAL["D"], rel=1e-12)


@pytest.mark.parametrize(
    ("estimates", "stds", "match"),
    [
        ([], [], "at least one"),
        ([NOMINAL], [], "1 estimates but 0"),
        ([{"R": 1.0}], [NOMINAL], r"an estimate has parameters \['R'\] but its std"),
        ([{"Q": 1.0}], [{"Q": 1.0}], "unknown parameter"),
        ([{**NOMINAL, "D": float("nan")}], [NOMINAL], "D must be positive"),
        ([NOMINAL], [{**NOMINAL, "L": -1.0}], "L must be non-negative"),
    ],
)
def test_baseline_refuses_bad_input(estimates: list, stds: list, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        form_baseline(estimates, stds)


# --- change against baseline -----------------------------------------------------------------------

# A 3-4-5 triangle: baseline spread 3 % from one test, a later test's std 4 % -> u = 5 %.
TRIANGLE = Baseline(
    parameters=dict(NOMINAL),
    std={p: 0.03 * v for p, v in NOMINAL.items()},
    n=1,
    since=T0,
    test_ids=["base"],
)


def _test_at(i: int, change_pct: Mapping[str, float], std_rel: float = 0.04) -> TestEstimate:
    return TestEstimate(
        f"x{i}",
        T0 + i * DAY,
        {p: v * (1.0 + change_pct.get(p, 0.0) / 100.0) for p, v in NOMINAL.items()},
        {p: std_rel * v for p, v in NOMINAL.items()},
    )


def test_change_in_percent_and_in_combined_std() -> None:
    point, _ = assess_test(_test_at(1, {"D": 6.0, "Kt": -2.5}), TRIANGLE, DetectorState.initial())
    d, kt, r = point.parameters["D"], point.parameters["Kt"], point.parameters["R"]
    assert d.change_pct == pytest.approx(6.0, abs=1e-9)
    assert d.std_pct == pytest.approx(5.0, abs=1e-9)  # sqrt(4^2 + 3^2 / 1)
    assert d.z == pytest.approx(1.2, abs=1e-9)
    assert kt.change_pct == pytest.approx(-2.5, abs=1e-9) and kt.z == pytest.approx(-0.5, abs=1e-9)
    assert r.change_pct == pytest.approx(0.0, abs=1e-9)


def test_a_test_scatters_at_least_as_much_as_the_baseline_spread() -> None:
    # Reported std 1 % < spread 3 %: one test scatters like the baseline tests did, sigma = 3 %,
    # and u = sqrt(3^2 + 3^2 / 1).
    point, _ = assess_test(_test_at(1, {"D": 3.0}, std_rel=0.01), TRIANGLE, DetectorState.initial())
    assert point.parameters["D"].std_pct == pytest.approx(3.0 * math.sqrt(2.0), abs=1e-9)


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


# --- health over a series: baseline, blame and faults -------------------------------------------------


def test_series_before_and_after_the_baseline(rng: np.random.Generator) -> None:
    tests = _series(7, _healthy, rng)
    early = assess_series(tests[:4])
    assert early.baseline is None and early.status == "unknown"
    assert [pt.status for pt in early.points] == ["unknown"] * 4
    assert all(pt.in_baseline and pt.parameters == {} for pt in early.points)
    full = assess_series(tests)
    assert full.baseline is not None and full.baseline.n == 5
    assert full.baseline.test_ids == [t.test_id for t in tests[:5]]
    assert full.baseline.since == tests[0].time_s
    assert [pt.status for pt in full.points] == ["unknown"] * 4 + ["ok"] * 3
    assert [pt.in_baseline for pt in full.points] == [True] * 5 + [False] * 2
    mean_d = np.mean([t.parameters["D"] for t in tests[:5]])
    expected = 100.0 * (tests[6].parameters["D"] / mean_d - 1.0)
    assert full.points[6].parameters["D"].change_pct == pytest.approx(expected, abs=1e-9)


def test_series_is_independent_of_arrival_order_and_skips_refused_tests(rng: np.random.Generator) -> None:
    tests = _series(12, lambda i: {"D": 1.25} if i >= 9 else {}, rng)
    refused = TestEstimate("bad", T0 + 2.5 * DAY, {}, {}, accepted=False)
    shuffled = [*tests, refused]
    random.Random(3).shuffle(shuffled)
    a, b = assess_series(tests), assess_series(shuffled)
    assert a.to_json() == b.to_json()
    assert "bad" not in {pt.test_id for pt in b.points}


def test_a_given_baseline_is_used_as_is(rng: np.random.Generator) -> None:
    tests = _series(8, _healthy, rng)
    given = form_baseline([NOMINAL] * 3, [{p: 0.001 * v for p, v in NOMINAL.items()}] * 3, test_ids=["t001"])
    health = assess_series(tests, baseline=given)
    assert health.baseline is given
    assert [pt.in_baseline for pt in health.points] == [False, True] + [False] * 6
    t = tests[3]
    assert health.points[3].parameters["L"].change_pct == pytest.approx(
        100.0 * (t.parameters["L"] / NOMINAL["L"] - 1.0), abs=1e-9
    )


@pytest.mark.parametrize(
    ("factors", "blame", "faults"),
    [
        ({"D": 1.25}, ["D"], ["friction"]),
        ({"L": 1.20, "R": 1.13}, ["L", "R"], ["winding"]),  # the paper's Fig. 11 fault
        ({"R": 1.12}, ["R"], ["winding"]),  # a bad connection: R alone
        ({"Kt": 0.92, "Ke": 0.92}, ["Kt", "Ke"], ["magnet"]),
        ({"J": 1.3}, ["J"], ["inertia"]),
        ({"D": 1.15}, ["D"], ["friction"]),  # between watch and alarm
        ({"D": 1.15, "L": 1.3}, ["L", "D"], ["winding", "friction"]),  # L at alarm, D at watch
    ],
)
def test_blame_and_fault_of_each_family(
    factors: dict[str, float], blame: list[str], faults: list[str], rng: np.random.Generator
) -> None:
    health = assess_series(_series(8, lambda i: factors if i >= 5 else {}, rng))
    assert health.points[4].status == "ok"
    assert health.points[5].status != "ok"  # the first test after the change
    assert health.blame == blame
    assert health.faults == faults
    worst = max(abs(f - 1.0) * 100.0 / DEFAULT_ALARM_PCT[p] for p, f in factors.items())
    assert health.status == ("alarm" if worst > 1.0 else "watch")


def test_series_is_json_friendly(rng: np.random.Generator) -> None:
    health = assess_series(_series(30, lambda i: {"D": 1.0 + 0.01 * max(0, i - 5)}, rng))
    text = json.dumps(health.to_json(), allow_nan=False)
    assert '"blame": ["D"]' in text
    # The hand-written JSON of a point is exactly what dataclasses.asdict gives.
    assert all(pt.to_json() == dataclasses.asdict(pt) for pt in health.points)
    assert health.to_json() == dataclasses.asdict(health)
    stored = json.loads(json.dumps(dataclasses.asdict(health.state)))
    assert DetectorState.from_json(stored) == health.state


def test_incremental_assessment_equals_the_whole_series(rng: np.random.Generator) -> None:
    # The backend may carry the detector state from test to test instead of re-walking.
    tests = _series(20, lambda i: {"D": 1.0 + 0.02 * max(0, i - 8)}, rng)
    whole = assess_series(tests)
    assert whole.baseline is not None
    head = assess_series(tests[:12])
    state = DetectorState.from_json(json.loads(json.dumps(dataclasses.asdict(head.state))))
    for test, expected in zip(tests[12:], whole.points[12:], strict=True):
        point, state = assess_test(test, whole.baseline, state)
        assert point == expected
    assert state == whole.state


# --- thresholds ----------------------------------------------------------------------------------


def test_defaults_are_tighter_for_winding_and_magnet_than_for_friction() -> None:
    th = Thresholds()
    assert th.watch_pct["D"] == 10.0 and th.alarm_pct["D"] == 20.0
    for p in ("R", "L", "Kt", "Ke"):
        assert th.watch_pct[p] < th.watch_pct["D"] and th.alarm_pct[p] < th.alarm_pct["D"]
    assert th.n_baseline == 5 and (th.cusum_k, th.cusum_h) == (0.5, 5.0)


def test_overrides_merge_fleet_then_actuator() -> None:
    fleet = {"watch_pct": {"D": 15.0}, "alarm_pct": {"D": 30.0}, "cusum_h": 6.0}
    actuator = {"watch_pct": {"R": 4.0}, "alarm_pct": {"D": 25.0}}
    th = Thresholds().merged(fleet, None, actuator)
    assert th.watch_pct["D"] == 15.0 and th.alarm_pct["D"] == 25.0
    assert th.watch_pct["R"] == 4.0 and th.alarm_pct["R"] == DEFAULT_ALARM_PCT["R"]
    assert th.watch_pct["L"] == DEFAULT_WATCH_PCT["L"] and th.cusum_h == 6.0
    assert Thresholds.from_json(json.loads(json.dumps(th.to_json()))) == th
    assert Thresholds(watch_pct={"D": 12.0}).watch_pct["R"] == DEFAULT_WATCH_PCT["R"]


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ({"watch": {"D": 15}}, r"unknown threshold setting\(s\) \['watch'\]"),
        ({"watch_pct": {"X": 1.0}}, r"watch_pct: unknown parameter\(s\) \['X'\]"),
        ({"watch_pct": {"D": -1.0}}, r"watch_pct.D must be a number of percent in \(0, 1000\]"),
        ({"watch_pct": {"D": "ten"}}, "watch_pct.D must be a number"),
        (
            {"watch_pct": {"D": 25.0}},
            r"D: the watch threshold \(25 %\) must be below the alarm threshold \(20 %\)",
        ),
        ({"alarm_pct": 20.0}, "alarm_pct must be a mapping"),
        ([("cusum_h", 6.0)], "a thresholds override must be a mapping, got list"),
        ({"n_baseline": 0}, r"n_baseline must be an integer in \[1, 100\]"),
        ({"n_baseline": 2.5}, "n_baseline must be an integer"),
        ({"cusum_h": 0.0}, r"cusum_h must be a number in \(0, 50\]"),
        ({"cusum_k": True}, r"cusum_k must be a number in \[0, 10\]"),
        ({"trend_window": 12, "trend_min_tests": 20}, "trend_min_tests must be .* at most trend_window"),
        # Settings so large that the assessment would silently stop working are refused.
        ({"cusum_h": 1e308}, r"cusum_h must be a number in \(0, 50\], got 1e\+308"),
        ({"watch_pct": {"D": 1e308}}, r"watch_pct.D must be a number of percent in \(0, 1000\]"),
        ({"alarm_pct": {"D": float("inf")}}, "alarm_pct.D must be a number of percent"),
        ({"n_baseline": 10**9}, r"n_baseline must be an integer in \[1, 100\]"),
        ({"trend_window": 10**6}, r"trend_window must be an integer in \[3, 1000\]"),
        ({"trend_confidence": 1.0}, r"trend_confidence must be a number in \[0.5, 0.9999\]"),
    ],
)
def test_override_validation_names_the_field(override: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Thresholds().merged(override)


@pytest.mark.parametrize(
    ("parameters", "std", "match"),
    [
        ({}, {}, "has no parameter"),
        ({"R": 1.0, "Q": 1.0}, {"R": 0.1, "Q": 0.1}, "unknown parameter"),
        ({"R": 1.0, "D": 1e-4}, {"R": 0.1}, r"has parameters \['D', 'R'\] but std of \['R'\]"),
    ],
)
def test_a_test_with_no_or_unknown_parameters_is_refused(parameters: dict, std: dict, match: str) -> None:
    bad = TestEstimate("t", T0, parameters, std)
    with pytest.raises(ValueError, match=match):
        assess_test(bad, TRIANGLE, DetectorState.initial())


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


# --- tests with a subset of the parameters (current-driven: D and J) -------------------------------

MECHANICAL = ("D", "J")


def _mechanical(t: TestEstimate) -> TestEstimate:
    """The test as a current-driven test sees it: D and J only."""
    return dataclasses.replace(
        t,
        parameters={p: t.parameters[p] for p in MECHANICAL},
        std={p: t.std[p] for p in MECHANICAL},
    )


def test_a_mechanical_only_series_has_a_baseline_of_its_parameters_and_flags_friction(
    rng: np.random.Generator,
) -> None:
    tests = [_mechanical(t) for t in _series(9, lambda i: {"D": 1.3} if i >= 6 else {}, rng)]
    health = assess_series(tests)
    assert health.baseline is not None and set(health.baseline.parameters) == set(MECHANICAL)
    assert set(health.forecasts) == set(MECHANICAL)
    mean_d = np.mean([t.parameters["D"] for t in tests[:5]])
    assert health.baseline.parameters["D"] == pytest.approx(mean_d, rel=1e-12)
    assert [pt.status for pt in health.points[:6]] == ["unknown"] * 4 + ["ok"] * 2
    assert health.points[6].status == "alarm" and health.blame == ["D"] and health.faults == ["friction"]
    assert all(set(pt.parameters) <= set(MECHANICAL) for pt in health.points)


def test_each_parameter_forms_from_the_tests_that_have_it(rng: np.random.Generator) -> None:
    # Five mechanical tests, then five voltage tests: D and J from the first five, R and the
    # others from the voltage tests alone (a mechanical test's absence is not a zero).
    full = _series(12, _healthy, rng)
    tests = [_mechanical(t) for t in full[:5]] + full[5:]
    health = assess_series(tests)
    b = health.baseline
    assert b is not None and set(b.parameters) == set(PARAMETER_NAMES)
    assert b.parameters["R"] == pytest.approx(np.mean([t.parameters["R"] for t in full[5:10]]), rel=1e-12)
    assert b.parameters["D"] == pytest.approx(np.mean([t.parameters["D"] for t in full[:5]]), rel=1e-12)
    assert b.test_ids == [t.test_id for t in full[:10]]
    # the sixth test: assessed on D and J, a (pending) member of R's baseline: its status is from D, J
    sixth = health.points[5]
    assert {p: ph.role for p, ph in sixth.parameters.items()} == {
        "R": "baseline",
        "L": "baseline",
        "D": "test",
        "J": "test",
        "Kt": "baseline",
        "Ke": "baseline",
    }
    assert sixth.status == "ok" and not sixth.in_baseline
    assert [pt.in_baseline for pt in health.points] == [True] * 5 + [False] * 4 + [False] * 3


def test_a_mechanical_test_carries_a_winding_alarm_and_does_not_move_its_detector(
    rng: np.random.Generator,
) -> None:
    tests = _series(9, lambda i: {"R": 1.3} if i >= 5 else {}, rng)
    tests.append(_mechanical(_estimate(9, {"R": 1.3}, rng)))
    health = assess_series(tests)
    before, last = health.points[-2], health.points[-1]
    assert before.parameters["R"].level == "alarm"
    assert last.parameters["R"].role == "carried" and last.parameters["R"] == dataclasses.replace(
        before.parameters["R"], role="carried"
    )
    assert last.status == "alarm" and last.blame == ["R"]
    assert health.state.cusum["R"] == before.parameters["R"].cusum
    # the forecast of R is made from the tests that measured it, not from the carried copy
    assert health.forecasts["R"].n_tests == 4
    # incrementally, from the stored previous point: the same
    head = assess_series(tests[:-1])
    point, state = assess_test(tests[-1], health.baseline, head.state, previous=head.points[-1])
    assert point == last and state == health.state

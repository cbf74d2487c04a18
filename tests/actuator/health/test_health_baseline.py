"""Health statistics (actuator.health): the baseline, a test's change against it, and the thresholds.

Oracles: numbers worked out by hand (a baseline of known numbers; a change on a 3-4-5 uncertainty
triangle) and the
validation messages of the threshold overrides.
"""

from __future__ import annotations

import json
import math

import pytest

from actuator.health import (
    DEFAULT_ALARM_PCT,
    DEFAULT_WATCH_PCT,
    Baseline,
    DetectorState,
    TestEstimate,
    Thresholds,
    assess_test,
    form_baseline,
)
from actuator.model.params import PARAMETER_NAMES
from tests.actuator.health.estimates import NOMINAL, T0, TRIANGLE, _test_at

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

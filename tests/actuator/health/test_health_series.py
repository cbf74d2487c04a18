"""Health statistics (actuator.health) over a series: baseline, blame and faults, and tests that
measure a subset of the parameters.

Oracles: the truth of seeded synthetic series (the fault injected, the baseline's tests) and
the whole-series assessment for the incremental one.
"""

from __future__ import annotations

import dataclasses
import json
import random

import numpy as np
import pytest

from actuator.health import (
    DEFAULT_ALARM_PCT,
    DetectorState,
    TestEstimate,
    assess_series,
    assess_test,
    form_baseline,
)
from actuator.model.params import PARAMETER_NAMES
from tests.actuator.health.estimates import DAY, NOMINAL, T0, _estimate, _healthy, _series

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


@pytest.mark.parametrize("seed", range(6))
def test_the_formed_baseline_given_back_gives_the_same_series(seed: int) -> None:
    # Oracle: the series that formed the baseline. The backend stores a formed baseline (its
    # test_ids: any parameter's members) and walks the period again with it on a late test or a
    # threshold change; a voltage test after D's members (a member of R's baseline only) must stay
    # assessed on D, J, not become their member.
    rng = np.random.default_rng(seed)
    order = random.Random(seed)
    tests = [
        t if order.random() < 0.4 else _mechanical(t)
        for t in _series(30, lambda i: {"D": 1.3, "R": 1.2} if i >= 20 else {}, rng)
    ]
    formed = assess_series(tests)
    assert formed.baseline is not None and set(formed.baseline.parameters) == set(PARAMETER_NAMES)
    again = assess_series(tests, baseline=formed.baseline)
    assert again.to_json() == formed.to_json()

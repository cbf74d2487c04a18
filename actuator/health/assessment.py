"""Health assessment: the level of each parameter and the actuator's status, test by test.

* **Health assessment**: a parameter is at ``watch`` (``alarm``) when a CUSUM detector has
  accumulated enough evidence that its change is beyond the watch (alarm) threshold in %; the
  actuator status is the worst parameter level; the parameters at watch or alarm are to blame,
  and their family names the fault (`FAULT_FAMILIES`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from actuator.health.cusum import _DETECTOR_NAMES, _DIRECTIONS, DetectorState, cusum_update
from actuator.health.detection import (
    Baseline,
    ParameterHealth,
    PointHealth,
    TestEstimate,
    _six,
    form_baseline,
)
from actuator.health.prognosis import Forecast, Projection, _actuator_forecast, forecast_parameter
from actuator.health.thresholds import FAULT_FAMILIES, STATUSES, Thresholds
from actuator.model.params import PARAMETER_NAMES

__all__ = ["SeriesHealth", "assess_series", "assess_test", "blame_and_faults", "summarise"]

_RANK = {name: rank for rank, name in enumerate(STATUSES)}


@dataclass(frozen=True)
class SeriesHealth:
    """The health of an actuator over a series of tests, and its state after the last one.

    Attributes
    ----------
    baseline : Baseline or None
        The baseline used (None while there are fewer accepted tests than ``n_baseline``).
    points : list of PointHealth
        One per accepted test, in time order.
    status : str
        Status after the last test (``unknown`` without a baseline).
    blame, faults : list of str
        As of the last test.
    time_to_alarm : Projection or None
        The earliest projection among the parameters not yet at alarm.
    projections : dict of str to Projection
        Every parameter with a significant trend towards its alarm threshold.
    state : DetectorState
        The detectors after the last test, to continue with `assess_test`.
    forecast : Forecast
        The actuator's answer to "when does it reach an alarm?": the earliest estimate (the same
        as ``time_to_alarm``), else a parameter already at alarm, else the reason why the
        parameter nearest its alarm threshold has no estimate.
    forecasts : dict of str to Forecast
        One per parameter (empty without a baseline).
    """

    baseline: Baseline | None
    points: list[PointHealth]
    status: str
    blame: list[str]
    faults: list[str]
    time_to_alarm: Projection | None
    projections: dict[str, Projection]
    state: DetectorState
    forecast: Forecast = field(default_factory=lambda: Forecast.none("no_baseline", "no baseline yet"))
    forecasts: dict[str, Forecast] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The series as a JSON-friendly dict."""
        return {
            "baseline": None if self.baseline is None else self.baseline.to_json(),
            "points": [pt.to_json() for pt in self.points],
            "status": self.status,
            "blame": list(self.blame),
            "faults": list(self.faults),
            "time_to_alarm": None if self.time_to_alarm is None else asdict(self.time_to_alarm),
            "projections": {p: asdict(pr) for p, pr in self.projections.items()},
            "state": asdict(self.state),
            "forecast": asdict(self.forecast),
            "forecasts": {p: asdict(f) for p, f in self.forecasts.items()},
        }


def _parameter_health(
    p: str,
    test: TestEstimate,
    baseline: Baseline,
    previous: Mapping[str, float],
    thresholds: Thresholds,
) -> ParameterHealth:
    mean = baseline.parameters[p]
    spread = baseline.std[p]
    # One test scatters by its own std or by the baseline spread, whichever is larger: the spread
    # carries test-to-test variation that a single test's std cannot see.
    sigma = max(test.std[p], spread)
    u_pct = 100.0 * math.sqrt(sigma**2 + spread**2 / baseline.n) / mean
    change = 100.0 * (test.parameters[p] / mean - 1.0)
    # A fixed parameter (e.g. a known Ke) has no uncertainty and no change.
    u_pct = max(u_pct, 1e-12)
    k, h = thresholds.cusum_k, thresholds.cusum_h
    cusum: dict[str, float] = {}
    for direction, sign in _DIRECTIONS:
        for level, limits in (("watch", thresholds.watch_pct), ("alarm", thresholds.alarm_pct)):
            name = f"{direction}_{level}"
            cusum[name] = cusum_update(previous[name], (sign * change - limits[p]) / u_pct, k, h)
    if max(cusum["up_alarm"], cusum["down_alarm"]) >= h:
        level_name = "alarm"
    elif max(cusum["up_watch"], cusum["down_watch"]) >= h:
        level_name = "watch"
    else:
        level_name = "ok"
    return ParameterHealth(change, u_pct, change / u_pct, cusum, level_name)


def blame_and_faults(
    parameters: Mapping[str, ParameterHealth], thresholds: Thresholds
) -> tuple[str, list[str], list[str]]:
    """Status, parameters to blame and the faults they suggest, from the per-parameter levels.

    Parameters
    ----------
    parameters : mapping of str to ParameterHealth
        One test's per-parameter health.
    thresholds : Thresholds
        For ranking: a parameter further past its alarm threshold is more to blame.

    Returns
    -------
    status : str
        The worst level (``ok`` when all are ok).
    blame : list of str
        Parameters at watch or alarm: alarm first, then by ``|change| / alarm threshold``.
    faults : list of str
        Fault codes (`FAULT_FAMILIES`) of the blamed parameters, in the order of their most
        blamed parameter.
    """

    def severity(p: str) -> tuple[int, float]:
        ph = parameters[p]
        return (_RANK[ph.level], abs(ph.change_pct) / thresholds.alarm_pct[p])

    blame = sorted((p for p, ph in parameters.items() if ph.level != "ok"), key=severity, reverse=True)
    faults: list[str] = []
    for p in blame:
        code = next(c for c, members in FAULT_FAMILIES.items() if p in members)
        if code not in faults:
            faults.append(code)
    status = max((ph.level for ph in parameters.values()), key=_RANK.__getitem__, default="ok")
    return status, blame, faults


def assess_test(
    test: TestEstimate,
    baseline: Baseline,
    state: DetectorState,
    thresholds: Thresholds | None = None,
) -> tuple[PointHealth, DetectorState]:
    """Assess one accepted test against the baseline and advance the detectors.

    Parameters
    ----------
    test : TestEstimate
        The next test in time order after the baseline.
    baseline : Baseline
        What it is compared with.
    state : DetectorState
        The detectors after the previous test (`DetectorState.initial` after the baseline).
    thresholds : Thresholds, optional
        Defaults if None.

    Returns
    -------
    point : PointHealth
        The test's health.
    state : DetectorState
        The detectors after this test.

    Raises
    ------
    ValueError
        If the test lacks a parameter or has a non-finite one.
    """
    return _assess(_validated(test), baseline, state, thresholds or Thresholds())


def _assess(
    test: TestEstimate, baseline: Baseline, state: DetectorState, thresholds: Thresholds
) -> tuple[PointHealth, DetectorState]:
    """`assess_test` for a test already validated."""
    per = {p: _parameter_health(p, test, baseline, state.cusum[p], thresholds) for p in PARAMETER_NAMES}
    status, blame, faults = blame_and_faults(per, thresholds)
    point = PointHealth(test.test_id, test.time_s, False, status, per, blame, faults)
    return point, DetectorState({p: dict(ph.cusum) for p, ph in per.items()})


def _validated(test: TestEstimate) -> TestEstimate:
    return replace(
        test,
        parameters=_six(f"test {test.test_id} parameters", test.parameters, positive=True),
        std=_six(f"test {test.test_id} std", test.std, positive=False),
    )


def _baseline_point(test: TestEstimate, baseline: Baseline | None, complete: bool) -> PointHealth:
    """A baseline member: its change against the baseline it helped form, no detection."""
    per: dict[str, ParameterHealth] = {}
    if baseline is not None:
        zero = dict.fromkeys(_DETECTOR_NAMES, 0.0)
        for p in PARAMETER_NAMES:
            mean = baseline.parameters[p]
            change = 100.0 * (test.parameters[p] / mean - 1.0)
            u_pct = max(100.0 * baseline.std[p] / mean, 1e-12)
            per[p] = ParameterHealth(change, u_pct, change / u_pct, dict(zero), "ok")
    return PointHealth(test.test_id, test.time_s, True, "ok" if complete else "unknown", per, [], [])


def assess_series(
    tests: Sequence[TestEstimate],
    thresholds: Thresholds | None = None,
    baseline: Baseline | None = None,
) -> SeriesHealth:
    """Assess a whole series of tests of one actuator, in time order, from its baseline.

    Parameters
    ----------
    tests : sequence of TestEstimate
        The tests of one baseline period, in any order; refused tests are skipped. Rerun it when a
        late test arrives: the result depends only on the tests, not on their arrival order.
    thresholds : Thresholds, optional
        Defaults if None.
    baseline : Baseline, optional
        The baseline to compare with (e.g. one set by a re-baseline). Tests named in its
        ``test_ids`` are marked as baseline members; every other test is assessed. If None, the
        first ``n_baseline`` accepted tests form it (`form_baseline`, ``since`` = the first test's
        time); until there are that many, the status is ``unknown``.

    Returns
    -------
    SeriesHealth
        One point per accepted test and the state after the last.
    """
    thresholds = thresholds or Thresholds()
    ordered = sorted((_validated(t) for t in tests if t.accepted), key=lambda t: t.time_s)
    if baseline is None:
        members = ordered[: thresholds.n_baseline]
        if len(members) == thresholds.n_baseline:
            baseline = form_baseline(
                [t.parameters for t in members],
                [t.std for t in members],
                since=members[0].time_s,
                test_ids=[t.test_id for t in members],
            )
        member_ids = {t.test_id for t in members}
    else:
        member_ids = set(baseline.test_ids)
    points: list[PointHealth] = []
    state = DetectorState.initial()
    # The baseline exists from its last member on: that member is the first point with a status.
    present = [t.test_id for t in ordered if t.test_id in member_ids]
    last_member = present[-1] if present and baseline is not None else None
    for test in ordered:
        if test.test_id in member_ids:
            points.append(_baseline_point(test, baseline, test.test_id == last_member))
        elif baseline is not None:
            point, state = _assess(test, baseline, state, thresholds)
            points.append(point)
    return _summarise(points, baseline, state, thresholds)


def summarise(
    points: list[PointHealth], baseline: Baseline | None, state: DetectorState, thresholds: Thresholds
) -> SeriesHealth:
    """The series' state from its points: status, blame and faults of the last, and projections.

    Only the last ``thresholds.trend_window`` assessed points matter, so an incremental caller
    (`assess_test` on a new test) passes just those, not the whole history.
    """
    return _summarise(points, baseline, state, thresholds)


def _summarise(
    points: list[PointHealth], baseline: Baseline | None, state: DetectorState, thresholds: Thresholds
) -> SeriesHealth:
    if baseline is None or not points:
        none = Forecast.none("no_baseline", "no baseline yet")
        return SeriesHealth(baseline, points, "unknown", [], [], None, {}, state, none, {})
    last = points[-1]
    assessed = [pt for pt in points if not pt.in_baseline]
    forecasts = {p: forecast_parameter(p, assessed, baseline, thresholds) for p in PARAMETER_NAMES}
    projections = {p: f.projection for p, f in forecasts.items() if f.projection is not None}
    earliest = min(projections.values(), key=lambda pr: pr.seconds, default=None)
    return SeriesHealth(
        baseline,
        points,
        last.status,
        last.blame,
        last.faults,
        earliest,
        projections,
        state,
        _actuator_forecast(forecasts, earliest, last.blame, thresholds),
        forecasts,
    )

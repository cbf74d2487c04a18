"""Health assessment: the level of each parameter and the actuator's status, test by test.

* **Health assessment**: a parameter is at ``watch`` (``alarm``) when a CUSUM detector has
  accumulated enough evidence that its change is beyond the watch (alarm) threshold in %; the
  actuator status is the worst parameter level; the parameters at watch or alarm are to blame,
  and their family names the fault (`FAULT_FAMILIES`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from collections.abc import Set as AbstractSet
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from actuator.health.cusum import _DETECTOR_NAMES, _DIRECTIONS, DetectorState, cusum_update
from actuator.health.detection import (
    Baseline,
    ParameterHealth,
    PointHealth,
    TestEstimate,
    _subset,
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
    previous: PointHealth | None = None,
) -> tuple[PointHealth, DetectorState]:
    """Assess one accepted test against the baseline and advance the detectors.

    Parameters
    ----------
    test : TestEstimate
        The next test in time order after the baseline; it may have a subset of the
        parameters (a current-driven test: D and J), and only those are assessed.
    baseline : Baseline
        What it is compared with; a parameter it lacks is not assessed.
    state : DetectorState
        The detectors after the previous test (`DetectorState.initial` after the baseline).
    thresholds : Thresholds, optional
        Defaults if None.
    previous : PointHealth, optional
        The previous test's health: the parameters this test lacks are carried from it (role
        ``carried``), so that a mechanical-only test does not hide a winding alarm.

    Returns
    -------
    point : PointHealth
        The test's health.
    state : DetectorState
        The detectors after this test.

    Raises
    ------
    ValueError
        If the test has no parameter, an unknown one, or a non-finite one.
    """
    carried = _carry(previous.parameters if previous is not None else {})
    return _assess(_validated(test), baseline, state, thresholds or Thresholds(), carried, frozenset())


def _carry(last: Mapping[str, ParameterHealth]) -> dict[str, ParameterHealth]:
    return {p: replace(ph, role="carried") for p, ph in last.items()}


def _assess(
    test: TestEstimate,
    baseline: Baseline,
    state: DetectorState,
    thresholds: Thresholds,
    carried: Mapping[str, ParameterHealth],
    members: AbstractSet[str],
    pending: AbstractSet[str] = frozenset(),
) -> tuple[PointHealth, DetectorState]:
    """`assess_test` for a test already validated.

    ``carried``: the last health of the parameters this test may lack; ``members``: the
    parameters whose baseline this test is one of the tests of; ``pending``: those of them
    whose baseline is completed only by a later test (the test has no status from them).
    """
    own: dict[str, ParameterHealth] = {}
    cusum = {p: dict(c) for p, c in state.cusum.items()}
    for p in test.parameters:
        if p not in baseline.parameters:
            continue
        if p in members:
            own[p] = _member_health(p, test, baseline)
        else:
            own[p] = _parameter_health(p, test, baseline, state.cusum[p], thresholds)
            cusum[p] = dict(own[p].cusum)
    per = {**{p: ph for p, ph in carried.items() if p not in own}, **own}
    per = {p: per[p] for p in PARAMETER_NAMES if p in per}
    known = {p: ph for p, ph in per.items() if p not in pending}
    status, blame, faults = blame_and_faults(known, thresholds)
    if not known:
        status = "unknown"
    in_baseline = bool(own) and all(ph.role == "baseline" for ph in own.values())
    point = PointHealth(test.test_id, test.time_s, in_baseline, status, per, blame, faults)
    return point, DetectorState(cusum)


def _validated(test: TestEstimate) -> TestEstimate:
    std = _subset(f"test {test.test_id} std", test.std, positive=False)
    parameters = _subset(f"test {test.test_id} parameters", test.parameters, positive=True)
    if set(std) != set(parameters):
        raise ValueError(
            f"test {test.test_id} has parameters {sorted(parameters)} but std of {sorted(std)}: "
            "give both for each"
        )
    return replace(test, parameters=parameters, std=std)


def _member_health(p: str, test: TestEstimate, baseline: Baseline) -> ParameterHealth:
    """A baseline member's parameter: its change against the baseline it helped form, no detection."""
    mean = baseline.parameters[p]
    change = 100.0 * (test.parameters[p] / mean - 1.0)
    u_pct = max(100.0 * baseline.std[p] / mean, 1e-12)
    zero = dict.fromkeys(_DETECTOR_NAMES, 0.0)
    return ParameterHealth(change, u_pct, change / u_pct, zero, "ok", "baseline")


def _form_per_parameter(
    ordered: Sequence[TestEstimate], n: int, given: Baseline | None
) -> tuple[Baseline | None, dict[str, list[str]]]:
    """The baseline of every parameter, and its members: each from the first ``n`` tests that
    have it (a given baseline's parameters are kept; their members are the first ``given.n`` of
    the tests it names that have them, which is how it was formed: a baseline formed here and
    given back gives the same series)."""
    members: dict[str, list[str]] = {}
    named = set(given.test_ids) if given is not None else set()
    parameters = dict(given.parameters) if given is not None else {}
    std = dict(given.std) if given is not None else {}
    for p in PARAMETER_NAMES:
        having = [t for t in ordered if p in t.parameters]
        if p in parameters:
            assert given is not None
            # a named test after them (e.g. a voltage test that is a member of R's baseline
            # only) is assessed on this parameter, as when the baseline formed
            members[p] = [t.test_id for t in having if t.test_id in named][: given.n]
            continue
        first = having[:n]
        if len(first) < n or not first:
            continue
        formed = form_baseline([{p: t.parameters[p]} for t in first], [{p: t.std[p]} for t in first])
        parameters[p], std[p] = formed.parameters[p], formed.std[p]
        members[p] = [t.test_id for t in first]
    if not parameters:
        return given, members
    if given is not None and set(parameters) == set(given.parameters):
        return given, members
    ids = {i for m in members.values() for i in m} | named
    since = given.since if given is not None else min(t.time_s for t in ordered if t.test_id in ids)
    return (
        Baseline(
            parameters={p: parameters[p] for p in PARAMETER_NAMES if p in parameters},
            std={p: std[p] for p in PARAMETER_NAMES if p in std},
            n=given.n if given is not None else n,
            since=since,
            test_ids=[t.test_id for t in ordered if t.test_id in ids],
        ),
        members,
    )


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
        late test arrives: the result depends only on the tests, not on their arrival order. A
        test may have a subset of the parameters (a current-driven test: D and J).
    thresholds : Thresholds, optional
        Defaults if None.
    baseline : Baseline, optional
        The baseline to compare with (e.g. one set by a re-baseline). Tests named in its
        ``test_ids`` are its members: for each parameter, the first ``n`` (its ``n``) of them
        that have it, as a baseline formed here is; every other test is assessed. A parameter
        it lacks is formed as below, and the baseline returned has it. If None, each parameter's
        baseline is the mean of the first ``n_baseline`` accepted tests that have it
        (`form_baseline`, ``since`` = the first member's time); until one parameter has that
        many, the status is ``unknown``.

    Returns
    -------
    SeriesHealth
        One point per accepted test and the state after the last.
    """
    thresholds = thresholds or Thresholds()
    ordered = sorted((_validated(t) for t in tests if t.accepted), key=lambda t: t.time_s)
    baseline, members = _form_per_parameter(ordered, thresholds.n_baseline, baseline)
    member_of: dict[str, set[str]] = {}
    last_member: dict[str, str] = {}
    for p, ids in members.items():
        for i in ids:
            member_of.setdefault(i, set()).add(p)
        if ids:
            last_member[p] = ids[-1]
    points: list[PointHealth] = []
    state = DetectorState.initial()
    # A parameter's baseline exists from its last member on: before, its members have no status.
    complete = {p for p in (baseline.parameters if baseline else {}) if p not in last_member}
    last: dict[str, ParameterHealth] = {}
    for test in ordered:
        mine = member_of.get(test.test_id, set())
        if baseline is None:
            points.append(PointHealth(test.test_id, test.time_s, True, "unknown", {}, [], []))
            continue
        complete |= {p for p in mine if last_member.get(p) == test.test_id}
        pending = {p for p in test.parameters if p in mine and p not in complete}
        carried = _carry({p: ph for p, ph in last.items() if p in complete})
        point, state = _assess(test, baseline, state, thresholds, carried, mine, pending)
        points.append(point)
        last.update({p: ph for p, ph in point.own().items() if p not in pending})
    return _summarise(points, baseline, state, thresholds)


def summarise(
    points: list[PointHealth], baseline: Baseline | None, state: DetectorState, thresholds: Thresholds
) -> SeriesHealth:
    """The series' state from its points: status, blame and faults of the last, and projections.

    Only the last ``thresholds.trend_window`` assessed points matter, so an incremental caller
    (`assess_test` on a new test) passes just those, not the whole history.
    """
    return _summarise(points, baseline, state, thresholds)


def _assessed(pt: PointHealth, p: str) -> bool:
    """The point's own estimate of ``p`` went through the detectors."""
    ph = pt.parameters.get(p)
    return ph is not None and ph.role == "test"


def _summarise(
    points: list[PointHealth], baseline: Baseline | None, state: DetectorState, thresholds: Thresholds
) -> SeriesHealth:
    if baseline is None or not points:
        none = Forecast.none("no_baseline", "no baseline yet")
        return SeriesHealth(baseline, points, "unknown", [], [], None, {}, state, none, {})
    last = points[-1]
    forecasts = {
        p: forecast_parameter(p, [pt for pt in points if _assessed(pt, p)], baseline, thresholds)
        for p in PARAMETER_NAMES
        if p in baseline.parameters
    }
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

"""Health of stored actuators: baselines, per-test assessment, status, alarms, trends.

The statistics are `actuator.health` (pure); this module feeds it the stored series and writes
back what it concludes. The assessment of a baseline period is recomputed from the stored tests
on every change, so a late upload (store-and-forward) lands in time order and re-baselines or new
thresholds apply to the whole period; only rows whose assessment can have changed are written.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from actuator import health
from backend.config import Settings
from backend.services.alarm_hysteresis import Hysteresis
from backend.services.alarms import Condition, sync_alarms
from backend.services.baselines import EPOCH, current_baseline
from backend.services.like_units import (
    estimate_of,
    fleet_baseline_for,
    thermal_of,
    update_fleet_value,
)
from backend.services.notify import status_changed
from contract.errors import Invalid
from db.models import Actuator, Baseline, FleetSetting, TestRun, utcnow

__all__ = [
    "clock_json",
    "effective_thresholds",
    "fleet_thresholds",
    "rebaseline",
    "refresh_health",
    "set_fleet_thresholds",
    "thresholds_for",
    "validate_thresholds",
]

FLEET_KEY = "thresholds"


def _fleet_override(session: Session) -> dict[str, Any] | None:
    row = session.get(FleetSetting, FLEET_KEY)
    return dict(row.value) if row is not None else None


def thresholds_for(session: Session, a: Actuator) -> health.Thresholds:
    """Defaults, then the fleet's overrides, then the actuator's."""
    return health.Thresholds().merged(_fleet_override(session), a.thresholds)


def validate_thresholds(override: dict[str, Any]) -> None:
    """Raise `Invalid` naming the bad key when an override is invalid."""
    try:
        health.Thresholds().merged(override)
    except (ValueError, TypeError) as exc:
        raise Invalid(f"thresholds: {exc}", field="thresholds") from None


def effective_thresholds(session: Session, a: Actuator) -> dict[str, Any]:
    return thresholds_for(session, a).to_json()


def fleet_thresholds(session: Session) -> dict[str, Any]:
    return health.Thresholds().merged(_fleet_override(session)).to_json()


def set_fleet_thresholds(session: Session, override: dict[str, Any]) -> dict[str, Any]:
    """Store the fleet's threshold overrides (validated); returns the merged result."""
    validate_thresholds(override)
    row = session.get(FleetSetting, FLEET_KEY)
    if row is None:
        session.add(FleetSetting(key=FLEET_KEY, value=override))
    else:
        row.value = override
    session.flush()
    return fleet_thresholds(session)


def _current_baseline(session: Session, a: Actuator) -> Baseline:
    """`current_baseline`; the first one, forming from the first accepted tests, is made here."""
    b = current_baseline(session, a)
    if b is None:
        b = Baseline(
            actuator_pk=a.id,
            state="forming",
            since=EPOCH,
            created_by="system",
            reason="the first accepted tests of the actuator",
        )
        session.add(b)
        session.flush()
    return b


def rebaseline(
    session: Session, a: Actuator, settings: Settings, *, since: datetime, reason: str, actor: str
) -> Baseline:
    """Start a new baseline from ``since``; the old one is kept as history."""
    for old in session.scalars(
        select(Baseline).where(Baseline.actuator_pk == a.id, Baseline.state.in_(("active", "forming")))
    ):
        old.state = "superseded"
    b = Baseline(actuator_pk=a.id, state="forming", since=since, created_by=actor, reason=reason)
    session.add(b)
    session.flush()
    refresh_health(session, a, settings, full=True)
    return b


def refresh_health(
    session: Session, a: Actuator, settings: Settings, *, full: bool = False, new: TestRun | None = None
) -> None:
    """Re-assess the actuator's current baseline period and update tests, actuator and alarms.

    Parameters
    ----------
    full : bool
        Rewrite every test of the period (after a re-baseline or a threshold change); otherwise
        only the tests from the first one not yet assessed against this baseline.
    new : TestRun, optional
        A test just stored. When it is the newest of an active baseline's period (the usual
        upload) only it is assessed, continuing the detectors from the previous test: the cost
        does not grow with the actuator's history. Otherwise the whole period is walked again.
    """
    th = thresholds_for(session, a)
    b = _current_baseline(session, a)
    given = _given_baseline(b)
    # A test with a parameter the baseline lacks (the first voltage tests of an actuator whose
    # baseline formed from current-driven ones) may complete it: then the whole period is walked.
    if (
        not full
        and new is not None
        and given is not None
        and _is_newest(a, new)
        and set(new.parameters()) <= set(given.parameters)
    ):
        _assess_newest(session, a, b, given, new, th, settings)
        return
    rows = list(
        session.scalars(
            select(TestRun)
            .where(TestRun.actuator_pk == a.id, TestRun.started_at >= b.since)
            .order_by(TestRun.started_at, TestRun.id)
        )
    )
    thermal = thermal_of(a)
    estimates = [estimate_of(t, thermal) for t in rows]
    series = health.assess_series(estimates, th, given)
    fleet = None
    if b.state == "forming" and series.baseline is not None:
        _activate(b, series.baseline)
        full = True  # the members were stored before the baseline existed: write them all
    elif given is not None and series.baseline is not None and series.baseline is not given:
        # a parameter's baseline formed from the tests that have it: the baseline gains it
        _extend(b, series.baseline)
        full = True
    elif b.state == "forming" and (fleet := fleet_baseline_for(session, a)) is not None:
        # A new unit of a known model is judged against its model until its own baseline forms.
        series = health.assess_series(estimates, th, fleet)
        full = True
    _write_points(rows, series, b, full)
    _update_actuator(session, a, series, b, settings, provisional=fleet is not None)


def _given_baseline(b: Baseline) -> health.Baseline | None:
    if b.state != "active" or not b.parameters or not b.std:
        return None
    return health.Baseline(
        parameters=b.parameters,
        std=b.std,
        # tests per parameter: each parameter forms from that many tests that have it, so the
        # members (any parameter's) can be more when some tests lack parameters
        n=b.n_required or len(b.test_uids),
        since=b.since.timestamp(),
        test_ids=list(b.test_uids),
    )


def _is_newest(a: Actuator, new: TestRun) -> bool:
    """No other test of the actuator is later: ``last_test_at`` is kept by every assessment."""
    return a.last_test_at is None or new.started_at >= a.last_test_at


def _assess_newest(
    session: Session,
    a: Actuator,
    b: Baseline,
    given: health.Baseline,
    new: TestRun,
    th: health.Thresholds,
    settings: Settings,
) -> None:
    """`refresh_health` for a new latest test: one detector step from the stored state."""
    stored = session.scalars(
        select(TestRun.health)
        .where(TestRun.actuator_pk == a.id, TestRun.started_at >= b.since, TestRun.id != new.id)
        .where(TestRun.accepted.is_(True), TestRun.health.is_not(None))
        .order_by(TestRun.started_at.desc(), TestRun.id.desc())
        .limit(th.trend_window)
    ).all()
    points = [health.PointHealth.from_json(h) for h in reversed(stored)]
    state = points[-1].detector_state() if points else health.DetectorState.initial()
    new.baseline_id = b.id
    if new.accepted:
        previous = points[-1] if points else None
        point, state = health.assess_test(estimate_of(new, thermal_of(a)), given, state, th, previous)
        points.append(point)
        new.status, new.health = point.status, point.to_json()
    else:
        new.status, new.health = None, None
    _update_actuator(session, a, health.summarise(points, given, state, th), b, settings, newest=new)


def _activate(b: Baseline, formed: health.Baseline) -> None:
    b.state = "active"
    b.parameters = dict(formed.parameters)
    b.std = dict(formed.std)
    b.test_uids = list(formed.test_ids)
    b.n_required = formed.n
    b.activated_at = utcnow()


def _extend(b: Baseline, formed: health.Baseline) -> None:
    """An active baseline with the parameters that formed since (their members added)."""
    b.parameters = dict(formed.parameters)
    b.std = dict(formed.std)
    b.test_uids = list(formed.test_ids)


def _write_points(rows: list[TestRun], series: health.SeriesHealth, b: Baseline, full: bool) -> None:
    points = {p.test_id: p for p in series.points}
    first_dirty = 0 if full else next((k for k, t in enumerate(rows) if t.baseline_id != b.id), len(rows))
    for t in rows[first_dirty:]:
        point = points.get(t.test_uid)
        t.baseline_id = b.id
        t.status = point.status if point is not None else None
        t.health = point.to_json() if point is not None else None


def _update_actuator(
    session: Session,
    a: Actuator,
    series: health.SeriesHealth,
    b: Baseline,
    settings: Settings,
    newest: TestRun | None = None,
    provisional: bool = False,
) -> None:
    """Carry the series' conclusions to the actuator row and its alarms.

    ``newest`` is a test known to be the actuator's latest (the usual upload): then the latest
    accepted test and time need no query when it was accepted. ``provisional``: the series was
    assessed against the model's fleet baseline while the actuator's own forms.
    """
    if newest is not None and newest.accepted:
        a.latest_test_id, a.last_test_at = newest.id, newest.started_at
    else:
        latest = session.scalar(
            select(TestRun.id)
            .where(TestRun.actuator_pk == a.id, TestRun.accepted.is_(True))
            .order_by(TestRun.started_at.desc(), TestRun.id.desc())
            .limit(1)
        )
        a.latest_test_id = latest
        a.last_test_at = session.scalar(
            select(TestRun.started_at)
            .where(TestRun.actuator_pk == a.id)
            .order_by(TestRun.started_at.desc())
            .limit(1)
        )
    previous = a.status
    judged = b.state == "active" or provisional
    a.status = series.status if judged else "unknown"
    a.blame = list(series.blame) if judged else []
    a.fault = ",".join(series.faults) if judged and series.faults else None
    last = series.points[-1] if series.points and judged else None
    if last is not None and last.parameters:
        worst = max(last.parameters, key=lambda p: abs(last.parameters[p].change_pct))
        a.worst_parameter, a.worst_change_pct = worst, round(abs(last.parameters[worst].change_pct), 4)
    else:
        a.worst_parameter, a.worst_change_pct = None, None
    a.time_to_alarm = _forecast_json(series, b, thresholds_n=_n_baseline(session, a), provisional=provisional)
    conditions = _conditions(last, series) if last is not None else []
    hysteresis = None  # without a baseline in force (a re-baseline) nothing holds the alarms up
    if last is not None and (conditions or a.open_alarms):
        th = thresholds_for(session, a)
        hysteresis = Hysteresis(series.points, th, settings.alarm_recovery_margin, settings.alarm_clear_tests)
    sync_alarms(session, a, conditions, hysteresis=hysteresis)
    update_fleet_value(session, a)
    if a.status != previous:
        status_changed(session, a, previous)


def _n_baseline(session: Session, a: Actuator) -> int:
    return thresholds_for(session, a).n_baseline


def _forecast_json(
    series: health.SeriesHealth, b: Baseline, thresholds_n: int, provisional: bool = False
) -> dict[str, Any]:
    """What the actuator's ``time_to_alarm`` column keeps: the projection's fields when there is
    an estimate (as before), and always ``forecast`` (the actuator's) and ``forecasts`` (one per
    parameter), so that the API can say why there is no estimate (`forecast_public`).
    ``provisional``: the series was judged against the model's fleet baseline (own one forming),
    whose forecast and changes are given like an own baseline's."""
    if b.state != "active" and not provisional:
        none = health.Forecast.none(
            "no_baseline", f"no baseline yet: it forms from the first {thresholds_n} accepted tests"
        )
        return {"forecast": none.to_json(), "forecasts": {}}
    out: dict[str, Any] = {}
    if series.time_to_alarm is not None:
        out.update(_projection_json(series.time_to_alarm))
    out["forecast"] = series.forecast.to_json()
    out["forecasts"] = {p: f.to_json() for p, f in series.forecasts.items()}
    return out


def clock_json(settings: Settings) -> dict[str, Any]:
    """The clock of the tests' times: ``rate`` (service time per wall-clock time) and in words."""
    rate = settings.clock_rate
    if rate == 1.0:
        return {"rate": 1.0, "label": "plant clock", "demo": False}
    per_minute = rate * 60.0  # service seconds per wall-clock minute
    for unit, secs in (("week", 604800.0), ("day", 86400.0), ("hour", 3600.0), ("minute", 60.0)):
        if per_minute >= secs:
            n = per_minute / secs
            words = f"{n:.3g} {unit}{'' if round(n, 3) == 1 else 's'} per minute"
            break
    else:
        words = f"{rate:.3g} times real time"
    return {"rate": rate, "label": f"demo clock: {words}", "demo": True}


def _projection_json(p: health.Projection) -> dict[str, Any]:
    return {
        "parameter": p.parameter,
        "seconds": p.seconds,
        "low_s": p.low_s,
        "high_s": p.high_s,
        "threshold_pct": p.threshold_pct,
        "confidence": p.confidence,
        "n_tests": p.n_tests,
        "slope_pct_per_day": p.slope_pct_per_s * 86400.0,
    }


def _conditions(last: health.PointHealth, series: health.SeriesHealth) -> list[Condition]:
    out = []
    for fault in series.faults:
        # a parameter the last test lacks is carried, so it is there once its baseline formed
        family = health.FAULT_FAMILIES[fault]
        params = [p for p in family if (ph := last.parameters.get(p)) is not None and ph.level != "ok"]
        if not params:
            continue
        severity = "alarm" if any(last.parameters[p].level == "alarm" for p in params) else "watch"
        changes = ", ".join(f"{p} {last.parameters[p].change_pct:+.1f} %" for p in params)
        out.append(
            Condition(fault, severity, tuple(params), f"{health.FAULT_DESCRIPTIONS[fault]} ({changes})")
        )
    return out

"""Rows -> API schemas (the one place that knows both shapes).

The routes answer with these, and the webhook events (`backend.services.notify`) carry them: a
webhook's ``data`` is the resource as the REST API gives it.
"""

from __future__ import annotations

from typing import Any, Literal

from sqlalchemy.orm import Session

from actuator import health
from actuator.identification.mechanical import NOT_IDENTIFIABLE
from actuator.model.thermal import Thermal
from backend.services.baselines import baseline_since, current_baseline
from backend.services.like_units import coefficients_json, referred_of, thermal_of
from contract.api.schemas import (
    ActuatorPublic,
    AlarmPublic,
    AnalysisPublic,
    BaselinePublic,
    ConstantsModel,
    TestPublic,
)
from db.models import Actuator, Alarm, Baseline, TestRun

__all__ = [
    "actuator_public",
    "alarm_public",
    "analysis_public",
    "baseline_public",
    "baseline_source",
    "forecast_public",
    "test_public",
]


def analysis_public(t: TestRun, thermal: Thermal | None = None) -> AnalysisPublic:
    """The analysis-result contract of a stored test; ``referred`` with the actuator's ``thermal``."""
    current = t.input == "current"
    fits = {}
    if t.fit_overall is not None and current:
        fits = {"position": t.fit_overall, "overall": t.fit_overall}
    elif t.fit_overall is not None:
        fits = {"current": t.fit_current or 0.0, "speed": t.fit_speed or 0.0, "overall": t.fit_overall}
    extra = (t.extra or {}) if t.accepted else {}
    assessed = t.parameters()
    return AnalysisPublic(
        parameters={**assessed, **extra.get("parameters", {})},
        std={**t.stds(), **extra.get("std", {})},
        fit_percent=fits,
        accepted=t.accepted,
        reasons=list(t.reasons),
        input="current" if current else "voltage",
        health_parameters=list(assessed),
        not_identified=dict(NOT_IDENTIFIABLE) if current else None,
        analysis_version=t.analysis_version or "1",
        referred=referred_of(t, thermal or Thermal()),
    )


def baseline_public(b: Baseline, session: Session | None = None) -> BaselinePublic:
    """A baseline; with a session, the first baseline's ``since`` is its first test's time."""
    return BaselinePublic(
        baseline_id=b.id,
        state=b.state,
        parameters=b.parameters,
        std=b.std,
        since=baseline_since(session, b) if session is not None else b.since,
        created_at=b.created_at,
        created_by=b.created_by,
        reason=b.reason,
        tests=list(b.test_uids),
        tests_required=b.n_required,
        activated_at=b.activated_at,
    )


def actuator_public(
    session: Session, a: Actuator, latest: TestRun | None = None, baseline: Baseline | bool | None = True
) -> ActuatorPublic:
    """An actuator with its latest accepted analysis and its baseline.

    ``latest`` and ``baseline`` may be passed in by list views that loaded them in bulk.
    """
    if latest is None and a.latest_test_id is not None:
        latest = session.get(TestRun, a.latest_test_id)
    b = current_baseline(session, a) if baseline is True else (baseline or None)
    thermal = thermal_of(a)
    source = baseline_source(a, b)
    return ActuatorPublic(
        actuator_id=a.actuator_id,
        name=a.name,
        constants=ConstantsModel(
            amplifier_gain=a.amplifier_gain, gear_ratio=a.gear_ratio, screw_lead_m=a.screw_lead_m
        ),
        known=a.known,
        tags=a.tags or {},
        thresholds=a.thresholds,
        model=a.model,
        thermal=coefficients_json(session, a, b, estimate=baseline is True),
        outlier=a.outlier,
        status=a.status,
        blame=list(a.blame or []),
        fault=a.fault,
        worst_change_pct=a.worst_change_pct,
        worst_parameter=a.worst_parameter,
        change_pct=_latest_change(latest, b) if source is not None else None,
        baseline_source=source,
        **forecast_public(a.time_to_alarm, a.status),
        open_alarms=a.open_alarms,
        tests_count=a.tests_count,
        last_test_at=a.last_test_at,
        latest=analysis_public(latest, thermal) if latest is not None else None,
        baseline=baseline_public(b, session) if b is not None else None,
        created_at=a.created_at,
        updated_at=a.updated_at,
    )


def baseline_source(a: Actuator, b: Baseline | None) -> Literal["own", "model"] | None:
    """What the actuator's health is judged against: its own active baseline, or its model's fleet
    baseline while its own forms (the only way a forming baseline leaves the status judged)."""
    if b is None:
        return None
    if b.state == "active":
        return "own"
    return "model" if b.state == "forming" and a.status != "unknown" else None


def _latest_change(latest: TestRun | None, b: Baseline | None) -> dict[str, float] | None:
    """The latest test's change per parameter [%], as its assessment against ``b`` stored it."""
    if latest is None or b is None or latest.baseline_id != b.id or not latest.health:
        return None
    per = latest.health.get("parameters") or {}
    return {p: float(v["change_pct"]) for p, v in per.items()} or None


def test_public(
    t: TestRun,
    actuator_id: str,
    health: dict[str, Any] | None = None,
    thermal: Thermal | None = None,
    *,
    settings: bool = False,
) -> TestPublic:
    """A stored test; ``settings`` adds its analysis settings (a deferred column: one query);
    ``referred`` uses the actuator's coefficients ``thermal``."""
    return TestPublic(
        test_uid=t.test_uid,
        actuator_id=actuator_id,
        started_at=t.started_at,
        received_at=t.received_at,
        uploaded_by=t.uploaded_by,
        sample_rate_hz=t.sample_rate_hz,
        n_samples=t.n_samples,
        temperature_c=t.temperature_c,
        raw_available=t.raw_purged_at is None and t.raw_bytes > 0,
        stored_bytes=t.raw_bytes,
        analysis=analysis_public(t, thermal),
        status=t.status,
        baseline_id=t.baseline_id,
        health=health,
        analysis_settings=t.analysis_settings if settings else None,
    )


def alarm_public(alarm: Alarm, actuator_id: str) -> AlarmPublic:
    return AlarmPublic(
        alarm_id=alarm.id,
        actuator_id=actuator_id,
        cause=alarm.cause,
        state=alarm.state,
        severity=alarm.severity,
        parameters=list(alarm.parameters),
        message=alarm.message,
        raised_at=alarm.raised_at,
        updated_at=alarm.updated_at,
        cleared_at=alarm.cleared_at,
        acknowledged_by=alarm.acknowledged_by,
        acknowledged_at=alarm.acknowledged_at,
        comment=alarm.comment,
        shelved=alarm.shelved_until is not None,
        shelved_until=alarm.shelved_until,
        shelved_at=alarm.shelved_at,
        shelved_by=alarm.shelved_by,
        shelve_reason=alarm.shelve_reason,
        escalation_level=alarm.escalation_level or 0,
        escalated_at=alarm.escalated_at,
    )


def forecast_public(stored: dict[str, Any] | None, status: str) -> dict[str, Any]:
    """The API's ``time_to_alarm``, ``forecast`` and ``forecasts`` from the stored column.

    ``time_to_alarm`` is the projection as it always was (None without an estimate). A row
    stored before forecasts existed has its forecast made from it (an estimate, or no baseline
    while the status is unknown; otherwise None until its next test)."""
    stored = dict(stored or {})
    forecast = stored.pop("forecast", None)
    forecasts = stored.pop("forecasts", None)
    tta = stored if "seconds" in stored else None
    if forecast is None:
        if tta is not None:
            forecast = {
                "state": "estimate",
                "parameter": tta.get("parameter"),
                "reason": f"projected from the trend of {tta.get('n_tests')} tests",
                "n_tests": tta.get("n_tests", 0),
                "change_pct": None,
                "slope_pct_per_day": tta.get("slope_pct_per_day"),
                "slope_std_pct_per_day": None,
                **{k: tta.get(k) for k in ("seconds", "low_s", "high_s", "threshold_pct", "confidence")},
            }
        elif status == "unknown":
            forecast = health.Forecast.none("no_baseline", "no baseline yet").to_json()
    return {"time_to_alarm": tta, "forecast": forecast, "forecasts": forecasts}

"""SQLAlchemy 2 models: the fleet registry, tests with their analyses, baselines, alarms, audit.

The tables hold what the service needs to answer quickly: per-test parameters are columns (a
trend of 1,000 tests is one indexed range scan, no JSON to parse), and each actuator row carries
its current health so that a fleet page of 10,000 actuators sorts and filters on indexed columns.
The raw signals are one compressed float32 blob per test (`backend.storage`).
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
    text,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

__all__ = [
    "LOOP_PARAMS",
    "PARAMS",
    "Actuator",
    "Alarm",
    "AlarmEvent",
    "ApiKey",
    "AuditEntry",
    "Base",
    "Baseline",
    "FleetSetting",
    "LoopTestRun",
    "Reanalysis",
    "TestRequest",
    "TestRun",
    "Webhook",
    "WebhookAttempt",
    "WebhookDelivery",
]

PARAMS = ("R", "L", "D", "J", "Kt", "Ke")


def utcnow() -> datetime:
    """Timezone-aware now (UTC)."""
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """Timestamps stored as UTC and always read back timezone-aware (SQLite forgets the zone)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime: timestamps must carry a timezone")
        return value.astimezone(UTC)

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


class Base(DeclarativeBase):
    """Declarative base with JSON for dicts and lists."""

    type_annotation_map: ClassVar[dict[Any, Any]] = {
        dict[str, Any]: JSON,
        list[Any]: JSON,
        datetime: UTCDateTime,
    }


class ApiKey(Base):
    """An API key: only its SHA-256 is stored; the prefix lets a person tell keys apart."""

    __tablename__ = "api_keys"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100))
    prefix: Mapped[str] = mapped_column(String(16), index=True)
    key_hash: Mapped[str] = mapped_column(String(64), unique=True)
    role: Mapped[str] = mapped_column(String(16))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    revoked_at: Mapped[datetime | None] = mapped_column(default=None)
    last_used_at: Mapped[datetime | None] = mapped_column(default=None)  # to the minute


class Actuator(Base):
    """One actuator of the fleet, with its current health (denormalised for the fleet list)."""

    __tablename__ = "actuators"
    id: Mapped[int] = mapped_column(primary_key=True)
    actuator_id: Mapped[str] = mapped_column(String(64), unique=True)
    name: Mapped[str] = mapped_column(String(200), default="", index=True)
    amplifier_gain: Mapped[float] = mapped_column(Float)
    gear_ratio: Mapped[float] = mapped_column(Float)
    screw_lead_m: Mapped[float] = mapped_column(Float)
    known: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    tags: Mapped[dict[str, Any]] = mapped_column(default=dict)
    thresholds: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    # Like units and temperature (issue 13): the actuator's type, its own temperature
    # coefficients (None: copper and NdFeB), its referred value in its model's distribution
    # (the median of its last tests) and the parameters for which it is an outlier of the model.
    model: Mapped[str | None] = mapped_column(String(64), default=None, index=True)
    thermal: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    fleet_value: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    outlier: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    status: Mapped[str] = mapped_column(String(16), default="unknown", index=True)
    blame: Mapped[list[Any]] = mapped_column(default=list)
    fault: Mapped[str | None] = mapped_column(String(32), default=None)
    worst_change_pct: Mapped[float | None] = mapped_column(Float, default=None, index=True)
    worst_parameter: Mapped[str | None] = mapped_column(String(4), default=None)
    time_to_alarm: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    open_alarms: Mapped[int] = mapped_column(Integer, default=0)
    latest_test_id: Mapped[int | None] = mapped_column(Integer, default=None)  # no FK: avoids a cycle
    last_test_at: Mapped[datetime | None] = mapped_column(default=None, index=True)
    tests_count: Mapped[int] = mapped_column(Integer, default=0)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)


class TestRun(Base):
    """One uploaded perturbation test and its analysis (kept forever; the raw data may expire)."""

    __tablename__ = "tests"
    __test__ = False  # not a pytest class
    __table_args__ = (Index("ix_tests_actuator_started", "actuator_pk", "started_at"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    test_uid: Mapped[str] = mapped_column(String(36), unique=True)
    actuator_pk: Mapped[int] = mapped_column(ForeignKey("actuators.id", ondelete="CASCADE"))
    started_at: Mapped[datetime] = mapped_column()
    received_at: Mapped[datetime] = mapped_column(default=utcnow)
    uploaded_by: Mapped[str] = mapped_column(String(100), default="")
    digest: Mapped[str] = mapped_column(String(64))
    sample_rate_hz: Mapped[float | None] = mapped_column(Float, default=None)
    n_samples: Mapped[int] = mapped_column(Integer)
    temperature_c: Mapped[float | None] = mapped_column(Float, default=None)
    raw: Mapped[bytes | None] = mapped_column(LargeBinary, default=None, deferred=True)
    raw_bytes: Mapped[int] = mapped_column(Integer, default=0)
    raw_purged_at: Mapped[datetime | None] = mapped_column(default=None)
    accepted: Mapped[bool] = mapped_column(Boolean)
    reasons: Mapped[list[Any]] = mapped_column(default=list)
    fit_current: Mapped[float | None] = mapped_column(Float, default=None)
    fit_speed: Mapped[float | None] = mapped_column(Float, default=None)
    fit_overall: Mapped[float | None] = mapped_column(Float, default=None)
    # The six parameters; null where the test does not determine one (a current-driven test has
    # no R, L, Ke, and its Kt is the drive's rated value, kept in ``extra``).
    p_R: Mapped[float | None] = mapped_column(Float, default=None)
    p_L: Mapped[float | None] = mapped_column(Float, default=None)
    p_D: Mapped[float | None] = mapped_column(Float, default=None)
    p_J: Mapped[float | None] = mapped_column(Float, default=None)
    p_Kt: Mapped[float | None] = mapped_column(Float, default=None)
    p_Ke: Mapped[float | None] = mapped_column(Float, default=None)
    s_R: Mapped[float | None] = mapped_column(Float, default=None)
    s_L: Mapped[float | None] = mapped_column(Float, default=None)
    s_D: Mapped[float | None] = mapped_column(Float, default=None)
    s_J: Mapped[float | None] = mapped_column(Float, default=None)
    s_Kt: Mapped[float | None] = mapped_column(Float, default=None)
    s_Ke: Mapped[float | None] = mapped_column(Float, default=None)
    # What the record perturbed: "voltage" (the six-parameter test) or "current" (a drive in
    # cyclic synchronous torque: the mechanical-only test).
    input: Mapped[str] = mapped_column(String(16), default="voltage", server_default="voltage")
    # Results that are not health parameters: a current-driven test's known Kt, Coulomb friction
    # and constant torque {"parameters": {...}, "std": {...}}; null for a voltage-driven test.
    extra: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    diagnostics: Mapped[dict[str, Any]] = mapped_column(default=dict, deferred=True)
    baseline_id: Mapped[int | None] = mapped_column(ForeignKey("baselines.id"), default=None)
    status: Mapped[str | None] = mapped_column(String(16), default=None)
    health: Mapped[dict[str, Any] | None] = mapped_column(default=None, deferred=True)
    # The method's version and settings of the analysis above (`actuator.identification.version`);
    # "1" for the rows stored before versioning, whose settings were not kept.
    analysis_version: Mapped[str] = mapped_column(String(16), default="1", server_default="1", index=True)
    analysis_settings: Mapped[dict[str, Any] | None] = mapped_column(default=None, deferred=True)

    def parameters(self) -> dict[str, float]:
        """The estimates of the six parameters the test has (empty when refused)."""
        if not self.accepted:
            return {}
        return {k: float(v) for k in PARAMS if (v := getattr(self, f"p_{k}")) is not None}

    def stds(self) -> dict[str, float]:
        """Their standard deviations (empty when refused)."""
        if not self.accepted:
            return {}
        return {k: float(v) for k in PARAMS if (v := getattr(self, f"s_{k}")) is not None}


class Reanalysis(Base):
    """The result of re-analysing a stored test with another method's version (``ema reanalyze``).

    ``staged``: computed, not yet in force (the test row keeps its old result); ``confirmed``: it
    became the test's result (``ema reanalyze --confirm``); ``previous``: the result the test
    had before a confirmation, kept. One row per test and version, so a re-run after a kill
    does nothing twice.
    """

    __tablename__ = "reanalyses"
    __table_args__ = (
        UniqueConstraint("test_pk", "analysis_version", name="uq_reanalyses_test_version"),
        Index("ix_reanalyses_version_state", "analysis_version", "state"),
    )
    id: Mapped[int] = mapped_column(primary_key=True)
    test_pk: Mapped[int] = mapped_column(ForeignKey("tests.id", ondelete="CASCADE"))
    analysis_version: Mapped[str] = mapped_column(String(16))
    settings: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    state: Mapped[str] = mapped_column(String(16), default="staged")  # staged | confirmed | previous
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    confirmed_at: Mapped[datetime | None] = mapped_column(default=None)
    accepted: Mapped[bool] = mapped_column(Boolean)
    reasons: Mapped[list[Any]] = mapped_column(default=list)
    fit_current: Mapped[float | None] = mapped_column(Float, default=None)
    fit_speed: Mapped[float | None] = mapped_column(Float, default=None)
    fit_overall: Mapped[float | None] = mapped_column(Float, default=None)
    p_R: Mapped[float | None] = mapped_column(Float, default=None)
    p_L: Mapped[float | None] = mapped_column(Float, default=None)
    p_D: Mapped[float | None] = mapped_column(Float, default=None)
    p_J: Mapped[float | None] = mapped_column(Float, default=None)
    p_Kt: Mapped[float | None] = mapped_column(Float, default=None)
    p_Ke: Mapped[float | None] = mapped_column(Float, default=None)
    s_R: Mapped[float | None] = mapped_column(Float, default=None)
    s_L: Mapped[float | None] = mapped_column(Float, default=None)
    s_D: Mapped[float | None] = mapped_column(Float, default=None)
    s_J: Mapped[float | None] = mapped_column(Float, default=None)
    s_Kt: Mapped[float | None] = mapped_column(Float, default=None)
    s_Ke: Mapped[float | None] = mapped_column(Float, default=None)
    diagnostics: Mapped[dict[str, Any]] = mapped_column(default=dict, deferred=True)


class Baseline(Base):
    """A baseline: the mean and spread of the first accepted tests since a point in time."""

    __tablename__ = "baselines"
    id: Mapped[int] = mapped_column(primary_key=True)
    actuator_pk: Mapped[int] = mapped_column(ForeignKey("actuators.id", ondelete="CASCADE"), index=True)
    state: Mapped[str] = mapped_column(String(16))  # forming | active | superseded
    since: Mapped[datetime] = mapped_column()
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    created_by: Mapped[str] = mapped_column(String(100), default="system")
    reason: Mapped[str] = mapped_column(Text, default="")
    n_required: Mapped[int] = mapped_column(Integer, default=5)
    parameters: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    std: Mapped[dict[str, Any] | None] = mapped_column(default=None)
    test_uids: Mapped[list[Any]] = mapped_column(default=list)
    activated_at: Mapped[datetime | None] = mapped_column(default=None)


class Alarm(Base):
    """An alarm with the ISA-18.2 style lifecycle; at most one open per actuator and cause."""

    __tablename__ = "alarms"
    __table_args__ = (
        Index("ix_alarms_actuator_cause_open", "actuator_pk", "cause", "is_open"),
        Index("ix_alarms_shelved_until", "shelved_until"),
    )
    id: Mapped[int] = mapped_column(primary_key=True)
    actuator_pk: Mapped[int] = mapped_column(ForeignKey("actuators.id", ondelete="CASCADE"))
    cause: Mapped[str] = mapped_column(String(32))
    severity: Mapped[str] = mapped_column(String(16))
    state: Mapped[str] = mapped_column(String(32), index=True)
    is_open: Mapped[bool] = mapped_column(Boolean, default=True)
    parameters: Mapped[list[Any]] = mapped_column(default=list)
    message: Mapped[str] = mapped_column(Text, default="")
    raised_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)
    cleared_at: Mapped[datetime | None] = mapped_column(default=None)
    acknowledged_by: Mapped[str | None] = mapped_column(String(100), default=None)
    acknowledged_at: Mapped[datetime | None] = mapped_column(default=None)
    comment: Mapped[str | None] = mapped_column(Text, default=None)
    # Shelving: no notification until ``shelved_until`` (then the timers unshelve it).
    shelved_until: Mapped[datetime | None] = mapped_column(default=None)
    shelved_at: Mapped[datetime | None] = mapped_column(default=None)
    shelved_by: Mapped[str | None] = mapped_column(String(100), default=None)
    shelve_reason: Mapped[str | None] = mapped_column(Text, default=None)
    # Escalation of an active alarm nobody acknowledged: its level and when its clock (re)started.
    escalation_level: Mapped[int] = mapped_column(default=0, server_default=text("0"))
    escalation_since: Mapped[datetime | None] = mapped_column(default=None)
    escalated_at: Mapped[datetime | None] = mapped_column(default=None)


class AlarmEvent(Base):
    """What happened to an alarm, by whom and when (its history)."""

    __tablename__ = "alarm_events"
    id: Mapped[int] = mapped_column(primary_key=True)
    alarm_pk: Mapped[int] = mapped_column(ForeignKey("alarms.id", ondelete="CASCADE"), index=True)
    at: Mapped[datetime] = mapped_column(default=utcnow)
    kind: Mapped[str] = mapped_column(String(32))
    actor: Mapped[str] = mapped_column(String(100))
    detail: Mapped[dict[str, Any]] = mapped_column(default=dict)


class AuditEntry(Base):
    """Every write: who, what, when."""

    __tablename__ = "audit_log"
    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    actor: Mapped[str] = mapped_column(String(100))
    role: Mapped[str] = mapped_column(String(16))
    action: Mapped[str] = mapped_column(String(64))
    target: Mapped[str] = mapped_column(String(200))
    detail: Mapped[dict[str, Any]] = mapped_column(default=dict)


class FleetSetting(Base):
    """Fleet-wide settings, such as the health thresholds."""

    __tablename__ = "fleet_settings"
    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    value: Mapped[dict[str, Any]] = mapped_column()
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)


class TestRequest(Base):
    """A test asked for by a person or a maintenance system; a gateway runs it.

    ``kind`` is ``test`` (a perturbation test, ``ema.test/1``) or ``loop`` (a closed-loop
    identification test on the live loop, ``ema.loop/1``).
    """

    __tablename__ = "test_requests"
    __test__ = False
    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(8), default="test", server_default="test")
    actuator_pk: Mapped[int] = mapped_column(ForeignKey("actuators.id", ondelete="CASCADE"), index=True)
    state: Mapped[str] = mapped_column(String(16), index=True)  # pending | running | done | failed
    requested_at: Mapped[datetime] = mapped_column(default=utcnow)
    requested_by: Mapped[str] = mapped_column(String(100))
    claimed_at: Mapped[datetime | None] = mapped_column(default=None)
    claimed_by: Mapped[str | None] = mapped_column(String(100), default=None)
    completed_at: Mapped[datetime | None] = mapped_column(default=None)
    test_uid: Mapped[str | None] = mapped_column(String(36), default=None)
    detail: Mapped[str] = mapped_column(Text, default="")


LOOP_PARAMS = ("mass_kg", "viscous_Ns_per_m", "coulomb_N", "offset_N")


class LoopTestRun(Base):
    """One closed-loop identification record (``ema.loop/1``) and its four load parameters."""

    __tablename__ = "loop_tests"
    __test__ = False
    __table_args__ = (Index("ix_loop_tests_actuator_started", "actuator_pk", "started_at"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    test_uid: Mapped[str] = mapped_column(String(36), unique=True)
    actuator_pk: Mapped[int] = mapped_column(ForeignKey("actuators.id", ondelete="CASCADE"))
    started_at: Mapped[datetime] = mapped_column()
    received_at: Mapped[datetime] = mapped_column(default=utcnow)
    uploaded_by: Mapped[str] = mapped_column(String(100), default="")
    digest: Mapped[str] = mapped_column(String(64))
    sample_rate_hz: Mapped[float | None] = mapped_column(Float, default=None)
    n_samples: Mapped[int] = mapped_column(Integer)
    force_per_unit: Mapped[float] = mapped_column(Float)
    accepted: Mapped[bool] = mapped_column(Boolean)
    reasons: Mapped[list[Any]] = mapped_column(default=list)
    fit_position: Mapped[float | None] = mapped_column(Float, default=None)
    p_mass_kg: Mapped[float | None] = mapped_column(Float, default=None)
    p_viscous_Ns_per_m: Mapped[float | None] = mapped_column(Float, default=None)
    p_coulomb_N: Mapped[float | None] = mapped_column(Float, default=None)
    p_offset_N: Mapped[float | None] = mapped_column(Float, default=None)
    s_mass_kg: Mapped[float | None] = mapped_column(Float, default=None)
    s_viscous_Ns_per_m: Mapped[float | None] = mapped_column(Float, default=None)
    s_coulomb_N: Mapped[float | None] = mapped_column(Float, default=None)
    s_offset_N: Mapped[float | None] = mapped_column(Float, default=None)
    diagnostics: Mapped[dict[str, Any]] = mapped_column(default=dict, deferred=True)

    def parameters(self) -> dict[str, float]:
        """The four estimates (empty when refused)."""
        if not self.accepted:
            return {}
        return {k: float(getattr(self, f"p_{k}")) for k in LOOP_PARAMS}

    def stds(self) -> dict[str, float]:
        """Their standard deviations (empty when refused)."""
        if not self.accepted:
            return {}
        return {k: float(getattr(self, f"s_{k}")) for k in LOOP_PARAMS}


class Webhook(Base):
    """A maintenance system's endpoint that gets events pushed (Standard Webhooks signatures).

    The signing secret has to be stored as it is (the signature is an HMAC made with it); the API
    shows it once, when the webhook is created.
    """

    __tablename__ = "webhooks"
    id: Mapped[int] = mapped_column(primary_key=True)
    url: Mapped[str] = mapped_column(String(2000))
    events: Mapped[list[Any]] = mapped_column(default=list)
    description: Mapped[str] = mapped_column(String(500), default="")
    secret: Mapped[str] = mapped_column(String(100))
    enabled: Mapped[bool] = mapped_column(Boolean, default=True)
    created_by: Mapped[str] = mapped_column(String(100), default="")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)


class WebhookDelivery(Base):
    """The outbox: one event for one webhook, written in the transaction of the change.

    ``msg_id`` is the ``webhook-id`` header, the same on every retry and replay; ``lane`` (the
    actuator id) orders deliveries: a webhook gets one lane's events one after the other.
    """

    __tablename__ = "webhook_deliveries"
    __table_args__ = (
        Index("ix_webhook_deliveries_due", "state", "next_attempt_at"),
        Index("ix_webhook_deliveries_lane", "webhook_id", "lane", "state", "id"),
    )
    id: Mapped[int] = mapped_column(primary_key=True)
    webhook_id: Mapped[int] = mapped_column(ForeignKey("webhooks.id", ondelete="CASCADE"))
    msg_id: Mapped[str] = mapped_column(String(64), index=True)
    event_type: Mapped[str] = mapped_column(String(64))
    lane: Mapped[str] = mapped_column(String(64), default="")
    payload: Mapped[str] = mapped_column(Text)
    state: Mapped[str] = mapped_column(String(16), default="pending")  # pending | delivered | failed
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    next_attempt_at: Mapped[datetime] = mapped_column(default=utcnow)
    leased_until: Mapped[datetime | None] = mapped_column(default=None)
    delivered_at: Mapped[datetime | None] = mapped_column(default=None)
    last_error: Mapped[str | None] = mapped_column(Text, default=None)


class WebhookAttempt(Base):
    """One try at sending a delivery: when, the HTTP status or the error, how long it took."""

    __tablename__ = "webhook_attempts"
    id: Mapped[int] = mapped_column(primary_key=True)
    delivery_id: Mapped[int] = mapped_column(
        ForeignKey("webhook_deliveries.id", ondelete="CASCADE"), index=True
    )
    at: Mapped[datetime] = mapped_column(default=utcnow)
    status_code: Mapped[int | None] = mapped_column(Integer, default=None)
    error: Mapped[str | None] = mapped_column(Text, default=None)
    duration_ms: Mapped[float] = mapped_column(Float, default=0.0)


class LiveLoop(Base):
    """An actuator whose position loop a gateway runs closed loop, as that gateway last said.

    A gateway (its API key) replaces all its rows with each report; a row past ``expires_at``
    (the gateway stopped reporting) no longer counts."""

    __tablename__ = "live_loops"
    key_id: Mapped[int] = mapped_column(primary_key=True)
    actuator_id: Mapped[str] = mapped_column(String(64), primary_key=True, index=True)
    gateway: Mapped[str] = mapped_column(String(200))
    reported_at: Mapped[datetime] = mapped_column(default=utcnow)
    expires_at: Mapped[datetime] = mapped_column(index=True)

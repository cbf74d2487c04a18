"""Pydantic schemas of the REST API v1: one family per resource, separate from the tables."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "AckRequest",
    "ActuatorCreate",
    "ActuatorPublic",
    "ActuatorUpdate",
    "ActuatorsPublic",
    "AlarmEventPublic",
    "AlarmPublic",
    "AlarmsPublic",
    "AnalysisPublic",
    "BaselinePublic",
    "BaselinesPublic",
    "ConstantsModel",
    "FleetSummary",
    "RebaselineRequest",
    "TestPublic",
    "TestsPublic",
]

Status = Literal["ok", "watch", "alarm", "unknown"]
AlarmState = Literal["active_unacknowledged", "active_acknowledged", "cleared_unacknowledged", "cleared"]


class ConstantsModel(BaseModel):
    """Known, non-ageing constants of an actuator."""

    amplifier_gain: float = Field(gt=0, description="Ag [V/V]", examples=[1.0])
    gear_ratio: float = Field(gt=0, description="motor revolutions per screw revolution", examples=[10.0])
    screw_lead_m: float = Field(gt=0, description="ballscrew lead [m]", examples=[0.005])


class ActuatorCreate(BaseModel):
    """Register an actuator."""

    model_config = ConfigDict(extra="forbid")
    actuator_id: str = Field(
        min_length=1, max_length=64, pattern=r"^[A-Za-z0-9._:-]+$", examples=["EMA-0001"]
    )
    name: str = Field(default="", max_length=200, examples=["left aileron, tail 42"])
    constants: ConstantsModel
    known: dict[str, float] | None = Field(default=None, description="known Ke, Kt or J (SI)")
    tags: dict[str, str] = Field(default_factory=dict, examples=[{"aircraft": "G-ABCD", "site": "EGLL"}])
    thresholds: dict[str, Any] | None = Field(default=None, description="per-actuator health thresholds")


class ActuatorUpdate(BaseModel):
    """Change an actuator's name, tags or thresholds (constants are part of its identity)."""

    model_config = ConfigDict(extra="forbid")
    name: str | None = Field(default=None, max_length=200)
    tags: dict[str, str] | None = None
    thresholds: dict[str, Any] | None = None


class AnalysisPublic(BaseModel):
    """The analysis-result contract of DESIGN.md."""

    parameters: dict[str, float]
    std: dict[str, float]
    fit_percent: dict[str, float]
    accepted: bool
    reasons: list[str]


class BaselinePublic(BaseModel):
    """A baseline: the mean and spread of the first accepted tests since ``since``."""

    baseline_id: int
    state: Literal["forming", "active", "superseded"]
    parameters: dict[str, float] | None
    std: dict[str, float] | None
    since: datetime
    created_at: datetime
    created_by: str
    reason: str
    tests: list[str]
    tests_required: int
    activated_at: datetime | None


class BaselinesPublic(BaseModel):
    data: list[BaselinePublic]
    count: int


class ActuatorPublic(BaseModel):
    """An actuator with its latest analysis, baseline and health."""

    actuator_id: str
    name: str
    constants: ConstantsModel
    known: dict[str, float] | None
    tags: dict[str, str]
    thresholds: dict[str, Any] | None
    status: Status
    blame: list[str]
    fault: str | None
    worst_change_pct: float | None
    worst_parameter: str | None
    time_to_alarm: dict[str, Any] | None
    open_alarms: int
    tests_count: int
    last_test_at: datetime | None
    latest: AnalysisPublic | None
    baseline: BaselinePublic | None
    created_at: datetime
    updated_at: datetime


class ActuatorsPublic(BaseModel):
    data: list[ActuatorPublic]
    count: int


class TestPublic(BaseModel):
    """A stored test and its analysis."""

    __test__ = False
    test_uid: str
    actuator_id: str
    started_at: datetime
    received_at: datetime
    uploaded_by: str
    sample_rate_hz: float | None
    n_samples: int
    raw_available: bool
    stored_bytes: int
    analysis: AnalysisPublic
    status: Status | None
    baseline_id: int | None
    health: dict[str, Any] | None


class TestsPublic(BaseModel):
    __test__ = False
    data: list[TestPublic]
    count: int


class AlarmPublic(BaseModel):
    """An alarm (DESIGN.md fields plus cause, message and times)."""

    alarm_id: int
    actuator_id: str
    cause: str
    state: AlarmState
    severity: Literal["watch", "alarm"]
    parameters: list[str]
    message: str
    raised_at: datetime
    updated_at: datetime
    cleared_at: datetime | None
    acknowledged_by: str | None
    acknowledged_at: datetime | None
    comment: str | None


class AlarmsPublic(BaseModel):
    data: list[AlarmPublic]
    count: int


class AlarmEventPublic(BaseModel):
    at: datetime
    kind: str
    actor: str
    detail: dict[str, Any]


class AckRequest(BaseModel):
    """Acknowledge an alarm; the comment says what is being done about it."""

    model_config = ConfigDict(extra="forbid")
    comment: str = Field(min_length=1, max_length=2000, examples=["brake inspection booked for Monday"])


class RebaselineRequest(BaseModel):
    """Start a new baseline (after maintenance): it forms from the next accepted tests."""

    model_config = ConfigDict(extra="forbid")
    reason: str = Field(min_length=1, max_length=2000, examples=["ballscrew replaced"])
    since: datetime | None = Field(default=None, description="first test time to include (default: now)")


class SeedingProgress(BaseModel):
    """A history load under way (``EMA_SEEDING_TOTAL``): tests stored so far of those expected."""

    done: int
    total: int


class FleetSummary(BaseModel):
    """Counts by status and the actuators that need attention first."""

    count: int
    by_status: dict[str, int]
    open_alarms: dict[str, int]
    worst: list[ActuatorPublic]
    seeding: SeedingProgress | None = Field(
        default=None, description="while a history load is under way: its progress; null otherwise"
    )

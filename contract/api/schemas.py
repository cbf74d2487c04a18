"""Pydantic schemas of the REST API v1: one family per resource, separate from the tables.

The parameters of paths and queries (FastAPI's ``Path`` and ``Query``) are in `backend.api.params`;
these are the bodies, which the dashboard's typed client is generated from.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field
from pydantic.json_schema import SkipJsonSchema

from contract.api.thermal import (
    ModelName,
    OutlierPublic,
    ReferredPublic,
    ThermalModel,
    ThermalPublic,
)
from contract.limits import INT32_MAX, PCT_MAX, SETTING_RANGES
from contract.record import Known, PositiveFinite, UtcTime
from contract.vocabulary import ActuatorId, AlarmState, Parameter, Status

__all__ = [
    "INT32_MAX",
    "NO_NUL",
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
    "ClockPublic",
    "ConstantsModel",
    "Detail",
    "FleetSummary",
    "ForecastPublic",
    "ParameterHealthPublic",
    "RebaselineRequest",
    "SearchText",
    "ShelveRequest",
    "TestHealthPublic",
    "TestPublic",
    "TestsPublic",
    "ThresholdsOverride",
    "TimeToAlarmPublic",
    "UnshelveRequest",
]

NO_NUL = r"^[^\x00]*$"
"""Text without NUL characters (PostgreSQL cannot store them in text)."""


Name = Annotated[str, Field(max_length=200, pattern=NO_NUL)]
Note = Annotated[str, Field(min_length=1, max_length=2000, pattern=NO_NUL)]
"""A comment or a reason: 1 to 2000 characters."""
Detail = Annotated[str, Field(max_length=2000, pattern=NO_NUL)]
SearchText = Annotated[str, Field(max_length=100, pattern=NO_NUL)]
TagKey = Annotated[str, Field(min_length=1, max_length=64, pattern=NO_NUL)]
TagValue = Annotated[str, Field(max_length=200, pattern=NO_NUL)]
Tags = Annotated[
    dict[TagKey, TagValue],
    Field(max_length=50, description="up to 50 tags: key (1-64 characters) -> value (up to 200)"),
]
Percent = Annotated[float, Field(strict=True, gt=0, le=PCT_MAX, allow_inf_nan=False)]


_R = SETTING_RANGES
NBaseline = Annotated[int, Field(strict=True, ge=_R["n_baseline"][0], le=_R["n_baseline"][1])]
CusumK = Annotated[float, Field(strict=True, ge=_R["cusum_k"][0], le=_R["cusum_k"][1], allow_inf_nan=False)]
CusumH = Annotated[float, Field(strict=True, gt=_R["cusum_h"][0], le=_R["cusum_h"][1], allow_inf_nan=False)]
TrendWindow = Annotated[int, Field(strict=True, ge=_R["trend_window"][0], le=_R["trend_window"][1])]
TrendMinTests = Annotated[int, Field(strict=True, ge=_R["trend_min_tests"][0], le=_R["trend_min_tests"][1])]
TrendConfidence = Annotated[
    float,
    Field(strict=True, ge=_R["trend_confidence"][0], le=_R["trend_confidence"][1], allow_inf_nan=False),
]
assert not any(_R[k][2] is False for k in _R if k != "cusum_h")  # the bounds above are inclusive


class ThresholdsOverride(BaseModel):
    """Partial thresholds: per parameter % change for watch and alarm, and detector settings.

    Missing keys keep the values in force (defaults, then the fleet's). After merging, each
    parameter's watch threshold must be below its alarm threshold and ``trend_min_tests`` at most
    ``trend_window``; otherwise the answer is 422 naming the field."""

    model_config = ConfigDict(extra="forbid")
    watch_pct: dict[Parameter, Percent] | None = Field(default=None, examples=[{"D": 15.0}])
    alarm_pct: dict[Parameter, Percent] | None = Field(default=None, examples=[{"D": 30.0}])
    n_baseline: NBaseline | None = None
    cusum_k: CusumK | None = None
    cusum_h: CusumH | None = None
    trend_window: TrendWindow | None = None
    trend_min_tests: TrendMinTests | None = None
    trend_confidence: TrendConfidence | None = None

    def to_override(self) -> dict[str, Any]:
        """The settings given (as stored and merged by the health service)."""
        return self.model_dump(exclude_none=True)


def _not_null(value: object) -> object:
    if value is None:
        raise ValueError('may not be null; omit it to keep the current value (a name may be "")')
    return value


class ConstantsModel(BaseModel):
    """Known, non-ageing constants of an actuator."""

    model_config = ConfigDict(extra="forbid")
    amplifier_gain: PositiveFinite = Field(description="Ag [V/V]", examples=[1.0])
    gear_ratio: PositiveFinite = Field(description="motor revolutions per screw revolution", examples=[10.0])
    screw_lead_m: PositiveFinite = Field(description="ballscrew lead [m]", examples=[0.005])


class ActuatorCreate(BaseModel):
    """Register an actuator."""

    model_config = ConfigDict(extra="forbid")
    actuator_id: ActuatorId
    name: Name = Field(default="", examples=["left aileron, tail 42"])
    constants: ConstantsModel
    known: Known = None
    tags: Tags = Field(default_factory=dict, examples=[{"aircraft": "G-ABCD", "site": "EGLL"}])
    thresholds: ThresholdsOverride | None = Field(default=None, description="per-actuator health thresholds")
    model: ModelName | None = None
    thermal: ThermalModel | None = Field(
        default=None, description="temperature coefficients (default: materials)"
    )


class ActuatorUpdate(BaseModel):
    """Change an actuator's name, tags or thresholds (constants are part of its identity).

    Omitted fields keep their values; ``thresholds: null`` drops the actuator's own thresholds
    (the fleet's apply again). ``name`` and ``tags`` may not be null."""

    model_config = ConfigDict(extra="forbid")
    name: Annotated[Name | SkipJsonSchema[None], AfterValidator(_not_null)] = None
    tags: Annotated[Tags | SkipJsonSchema[None], AfterValidator(_not_null)] = None
    thresholds: ThresholdsOverride | None = None
    model: ModelName | None = Field(default=None, description="the model (type); null: none")
    thermal: ThermalModel | None = Field(
        default=None, description="temperature coefficients (maintainer); null: back to the materials'"
    )


class AnalysisPublic(BaseModel):
    """The analysis result of one test (docs/api.md): estimates, spreads, fits, verdict."""

    parameters: dict[str, float] = Field(
        description="the estimates [SI]: R, L, D, J, Kt, Ke of a voltage-driven test; D, J, Kt (the "
        "drive's rated value, std 0), coulomb_Nm and offset_Nm of a current-driven one"
    )
    std: dict[str, float]
    fit_percent: dict[str, float]
    accepted: bool
    reasons: list[str]
    input: Literal["voltage", "current"] = Field(
        "voltage",
        description='what the test perturbed: "voltage" (the six-parameter test) or "current" (a '
        "drive in cyclic synchronous torque: the mechanical-only test)",
    )
    health_parameters: list[str] = Field(
        default_factory=list,
        description="the parameters of this test that the health assessment (baseline, CUSUM, "
        "trend, alarms) compares: the six of a voltage-driven test, D and J of a current-driven "
        "one; empty when refused",
        examples=[["D", "J"]],
    )
    not_identified: dict[str, str] | None = Field(
        default=None,
        description="parameters the test cannot determine, each with the reason (a current-driven "
        "test: R, L, Ke); null otherwise",
    )
    analysis_version: str = Field(
        "1",
        description='the analysis method\'s version that made this result ("1": stored before '
        "results were versioned); `ema reanalyze` brings old tests to the current one",
        examples=["2"],
    )
    referred: ReferredPublic | None = Field(
        default=None, description="for a test with a temperature: the parameters referred to 20 C"
    )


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


ForecastState = Literal["estimate", "alarm", "not_significant", "improving", "too_few_tests", "no_baseline"]


class ForecastPublic(BaseModel):
    """When a parameter reaches its alarm threshold, or why that cannot be said yet.

    Times are on the clock of the tests' timestamps (`ClockPublic`: the demo's runs fast)."""

    state: ForecastState = Field(
        description="estimate: seconds/low_s/high_s are set; alarm: at alarm already; not_significant: "
        "the trend's slope is not significant after n_tests; improving: the change is heading back to "
        "zero; too_few_tests: fewer than needed since the baseline; no_baseline: none yet"
    )
    parameter: str | None
    reason: str = Field(examples=["trend not significant after 12 tests"])
    n_tests: int
    change_pct: float | None = Field(default=None, description="the change at the last test [%]")
    slope_pct_per_day: float | None = Field(default=None, description="fitted rate of change [%/day]")
    slope_std_pct_per_day: float | None = None
    seconds: float | None = Field(default=None, description="from the last test to the alarm threshold [s]")
    low_s: float | None = None
    high_s: float | None = None
    threshold_pct: float | None = None
    confidence: float | None = None


class ClockPublic(BaseModel):
    """The clock of the tests' timestamps: ``rate`` service time per wall-clock time (1 on a
    plant; the demo's simulated actuators age a day a minute, 1440)."""

    rate: float
    label: str = Field(examples=["demo clock: 1 day per minute"])
    demo: bool


class BaselinesPublic(BaseModel):
    data: list[BaselinePublic]
    count: int


class TimeToAlarmPublic(BaseModel):
    """The projection of the worst parameter's trend to its alarm threshold (null: none).

    Times are on the clock of the tests' timestamps (`ClockPublic`)."""

    model_config = ConfigDict(extra="allow")
    parameter: str | None = None
    seconds: float = Field(description="from the last test to the alarm threshold [s]")
    low_s: float | None = Field(default=None, description="lower end of the interval [s]")
    high_s: float | None = Field(default=None, description="upper end of the interval [s]")
    threshold_pct: float | None = None
    confidence: float | None = None
    n_tests: int | None = None
    slope_pct_per_day: float | None = None


class ActuatorPublic(BaseModel):
    """An actuator with its latest analysis, baseline and health."""

    actuator_id: str
    name: str
    constants: ConstantsModel
    known: dict[str, float] | None
    tags: dict[str, str]
    thresholds: dict[str, Any] | None
    model: str | None = None
    thermal: ThermalPublic | None = None
    outlier: OutlierPublic | None = Field(
        default=None, description="against the other units of its model (null: no model or no test)"
    )
    status: Status
    blame: list[str]
    fault: str | None
    worst_change_pct: float | None
    worst_parameter: str | None
    change_pct: dict[Parameter, float] | None = Field(
        default=None,
        description="each parameter's change at the latest accepted test against the baseline it is judged "
        "against (`baseline_source`) [%]; null while there is none",
    )
    baseline_source: Literal["own", "model"] | None = Field(
        default=None,
        description="what the health is judged against: the actuator's own active baseline, or, while its "
        "own is still forming, its model's fleet baseline (the median of its like units); null: neither",
    )
    time_to_alarm: TimeToAlarmPublic | None = Field(
        description="the projection to the alarm threshold, when there is one (`forecast` says why not)"
    )
    forecast: ForecastPublic | None = Field(
        default=None, description="always set once assessed: the time to alarm, or why there is none"
    )
    forecasts: dict[str, ForecastPublic] | None = Field(default=None, description="one per parameter")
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


class ParameterHealthPublic(BaseModel):
    """One parameter of a test's assessment against its baseline."""

    model_config = ConfigDict(extra="allow")
    change_pct: float = Field(description="change against the baseline [%]")
    std_pct: float = Field(description="its standard uncertainty [%]")
    z: float = Field(description="the change in standard uncertainties [-]")
    cusum: dict[str, float] = Field(
        description="the CUSUM detectors after this test, up_/down_ watch and alarm [standard uncertainties]"
    )
    level: Literal["ok", "watch", "alarm"]


class TestHealthPublic(BaseModel):
    """A test's assessment against the baseline it was compared with (empty parameters while
    there is none)."""

    model_config = ConfigDict(extra="allow")
    test_id: str
    time_s: float = Field(description="the test's time [s since the epoch]")
    in_baseline: bool = Field(description="the test is one of its baseline's members")
    status: Status
    parameters: dict[Parameter, ParameterHealthPublic]
    blame: list[str]
    faults: list[str]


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
    temperature_c: float | None = None
    raw_available: bool
    stored_bytes: int
    analysis: AnalysisPublic
    status: Status | None
    baseline_id: int | None
    health: TestHealthPublic | None
    analysis_settings: dict[str, Any] | None = Field(
        None,
        description="the settings the analysis ran with (acceptance thresholds, tolerances); given "
        "by GET /tests/{test_uid}, null in lists and for results stored before versioning",
    )


class TestsPublic(BaseModel):
    __test__ = False
    data: list[TestPublic]
    count: int


class AlarmPublic(BaseModel):
    """An alarm: what raised it, its state, severity, parameters, message and times."""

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
    shelved: bool = Field(default=False, description="shelved: it changes as usual but notifies nobody")
    shelved_until: datetime | None = Field(default=None, description="when the shelf ends by itself")
    shelved_at: datetime | None = None
    shelved_by: str | None = None
    shelve_reason: str | None = None
    escalation_level: int = Field(
        default=0,
        description="0, or how many times it escalated while active and unacknowledged "
        "(every EMA_ALARM_ESCALATE_AFTER_S)",
    )
    escalated_at: datetime | None = Field(default=None, description="its last escalation")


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
    comment: Note = Field(examples=["brake inspection booked for Monday"])


class ShelveRequest(BaseModel):
    """Shelve an alarm: it notifies nobody until ``until``, then it is unshelved by itself."""

    model_config = ConfigDict(extra="forbid")
    reason: Note = Field(examples=["sensor cable replaced on Friday; the drift is known"])
    until: UtcTime = Field(description="when the shelf ends (in the future, at most EMA_ALARM_MAX_SHELVE_S)")


class UnshelveRequest(BaseModel):
    """End a shelf before its time."""

    model_config = ConfigDict(extra="forbid")
    comment: str = Field(default="", max_length=2000, pattern=NO_NUL)


class RebaselineRequest(BaseModel):
    """Start a new baseline (after maintenance): it forms from the next accepted tests."""

    model_config = ConfigDict(extra="forbid")
    reason: Note = Field(examples=["ballscrew replaced"])
    since: UtcTime | None = Field(default=None, description="first test time to include (default: now)")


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
    clock: ClockPublic | None = None

    seeding: SeedingProgress | None = Field(
        default=None, description="while a history load is under way: its progress; null otherwise"
    )

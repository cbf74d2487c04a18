"""The API's answers about health that had no schema: thresholds, the trend, raw
signals, the audit log and the roles.

The trend and the raw signals are served as pre-serialised JSON (orjson, for speed); these models
describe them in the OpenAPI document (the dashboard's typed client is generated from it).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from contract.api.schemas import ClockPublic, ForecastPublic
from contract.vocabulary import Parameter, Status

__all__ = [
    "AuditEntryPublic",
    "AuditPublic",
    "RawSignalsPublic",
    "RolePublic",
    "RolesPublic",
    "ThresholdsPublic",
    "TrendBaselinePublic",
    "TrendParameterPublic",
    "TrendPublic",
    "TrendThresholds",
    "WhoAmIPublic",
]

Column = list[float | None]
"""A column of numbers, null where there is none (a refused test, no baseline, a NaN sample)."""


class ThresholdsPublic(BaseModel):
    """The health thresholds in force: per parameter |change| against baseline [%] for a watch
    and for an alarm, and the settings of the detectors (see `ThresholdsOverride`)."""

    watch_pct: dict[Parameter, float] = Field(examples=[{"R": 5.0, "L": 5.0, "D": 10.0}])
    alarm_pct: dict[Parameter, float] = Field(examples=[{"R": 10.0, "L": 10.0, "D": 20.0}])
    n_baseline: int = Field(description="accepted tests that form a baseline")
    cusum_k: float = Field(description="CUSUM reference value [standard uncertainties]")
    cusum_h: float = Field(description="CUSUM decision interval [standard uncertainties]")
    trend_window: int = Field(description="most recent tests of the time-to-alarm projection")
    trend_min_tests: int = Field(description="fewest tests for a projection")
    trend_confidence: float = Field(description="confidence of the projection interval [-]")


class TrendParameterPublic(BaseModel):
    """One parameter's columns, one entry per test: value and std [SI], change against the
    test's own baseline and its std [%]."""

    value: Column
    std: Column
    change_pct: Column
    std_pct: Column
    measured: Column | None = Field(
        default=None, description="the value as measured, before referral to 20 C [SI]"
    )
    measured_change_pct: Column | None = Field(
        default=None, description="change of the as-measured value against the baseline [%]"
    )


class TrendBaselinePublic(BaseModel):
    baseline_id: int
    state: Literal["forming", "active", "superseded"]
    since: str = Field(description="ISO 8601 time of the first test it includes")
    reason: str
    activated_at: str | None
    parameters: dict[str, float] | None


class TrendThresholds(BaseModel):
    watch_pct: dict[str, float]
    alarm_pct: dict[str, float]
    cusum_h: float | None = None


class TrendPublic(BaseModel):
    """An actuator's trend, columnar: one entry per test in every list, oldest first."""

    actuator_id: str
    status: Status
    t: list[str] = Field(description="ISO 8601 times of the tests")
    test_uid: list[str]
    accepted: list[bool]
    baseline_id: list[int | None]
    status_at_test: list[Status | None]
    analysis_version: list[str] = Field(description="the analysis method's version of each point")
    analysis_versions: dict[str, int] = Field(description="points per version (more than one: mixed)")
    temperature_c: list[float | None] | None = Field(
        default=None, description="each test's winding temperature at its start [C], null when not recorded"
    )
    referred: list[bool] | None = Field(
        default=None,
        description="whether each point's values are referred to 20 C (accepted, with a temperature)",
    )
    baseline_source: list[Literal["own", "model"] | None] | None = Field(
        default=None,
        description="what each test's change is against: its own baseline, or its model's fleet baseline "
        "(while its own forms, `model_baseline`); null: none to compare with",
    )
    model_baseline: dict[str, float] | None = Field(
        default=None,
        description="the model's fleet baseline [SI] the forming tests are compared with (null: not in use)",
    )
    thresholds: TrendThresholds
    forecast: ForecastPublic | None = None
    forecasts: dict[str, ForecastPublic] | None = None
    baselines: list[TrendBaselinePublic]
    parameters: dict[Parameter, TrendParameterPublic]
    clock: ClockPublic


class RawSignalsPublic(BaseModel):
    """A test's stored signals as JSON columns: ``t`` [s] and ``u`` [V], ``i`` [A], ``w`` [rad/s],
    ``x`` [m] when recorded, ``model_i`` and ``model_w`` (the fitted model) for an accepted test.

    With ``max_points`` the answer is a min/max view instead: ``n_samples``, ``bucket_samples``,
    ``t`` (each bucket's first time) and ``<signal>_min``, ``<signal>_max`` per signal."""

    model_config = ConfigDict(extra="allow")
    test_uid: str
    actuator_id: str
    sample_rate_hz: float | None
    t: Column
    u: Column | None = Field(default=None, description="the demand [V] (absent from the min/max view)")
    i: Column | None = Field(default=None, description="the measured current [A]")
    w: Column | None = Field(default=None, description="the measured motor speed [rad/s]")
    x: Column | None = Field(default=None, description="the position [m], when recorded")
    model_i: Column | None = Field(default=None, description="the identified model's current [A]")
    model_w: Column | None = Field(default=None, description="the identified model's speed [rad/s]")
    n_samples: int | None = Field(default=None, description="with max_points: the samples")
    bucket_samples: int | None = Field(default=None, description="with max_points: samples per bucket")


class AuditEntryPublic(BaseModel):
    at: str = Field(description="ISO 8601 time")
    actor: str
    role: str
    action: str
    target: str
    detail: dict[str, object]


class AuditPublic(BaseModel):
    data: list[AuditEntryPublic]
    count: int


class RolePublic(BaseModel):
    """A role of API keys and what it may do (every role may read)."""

    role: str = Field(examples=["maintainer"])
    key_prefix: str = Field(description="how its keys begin, e.g. ema_ma_", examples=["ema_ma_"])
    may: list[str] = Field(examples=[["ack_alarm", "rebaseline", "request_test"]])


class RolesPublic(BaseModel):
    data: list[RolePublic]
    count: int


class WhoAmIPublic(BaseModel):
    """Who the presented key is: its name, its role and what that role may do besides reading."""

    name: str = Field(examples=["maintainer key 3"])
    role: str = Field(
        description="viewer, maintainer, gateway, admin; public without a key", examples=["maintainer"]
    )
    may: list[str] = Field(examples=[["ack_alarm", "rebaseline", "request_test"]])

"""The test-record contract ``ema.test/1``: reading, validating and writing records.

Structural problems (not JSON, wrong schema, missing fields) raise `RecordError` with a one-line
message. Problems of the data itself (NaN samples, unequal lengths, a missing sample rate) are
not errors here: the analysis refuses such a record with reasons, as the contract asks.
"""

from __future__ import annotations

import hashlib
import json
import uuid
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    AfterValidator,
    AwareDatetime,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    WithJsonSchema,
)

from actuator.identification.analysis import AnalysisResult, analyze
from actuator.model.params import Constants as PhysicalConstants
from actuator.model.params import DriveLimits
from actuator.model.simulate import Trajectory
from actuator.model.thermal import TEMPERATURE_RANGE_C, Thermal, refer

__all__ = [
    "ACTUATOR_ID_MAX",
    "ACTUATOR_ID_PATTERN",
    "SCHEMA",
    "ActuatorId",
    "Known",
    "PositiveFinite",
    "RecordError",
    "TestRecord",
    "UtcTime",
    "analyze_record",
    "load_record",
    "record_from_trajectory",
    "validate_record",
]

SCHEMA = "ema.test/1"

ACTUATOR_ID_PATTERN = r"^[A-Za-z0-9._:-]+$"
"""What an actuator id may be made of: letters, digits and ``. _ : -`` (no ``/``, markup, NUL)."""
ACTUATOR_ID_MAX = 64
"""Longest actuator id [characters] (the registry's column)."""

ActuatorId = Annotated[
    str,
    Field(min_length=1, max_length=ACTUATOR_ID_MAX, pattern=ACTUATOR_ID_PATTERN, examples=["EMA-0001"]),
]
"""An actuator id, the same rule for a registration and for an uploaded record."""

YEARS = (1970, 2099)
"""The years a time may have (in its own timezone), so that it is a real test's time in any zone."""
_YEAR_PATTERN = r"^(19[7-9][0-9]|20[0-9][0-9])-"


def _text_time(value: object) -> object:
    if not isinstance(value, str | datetime):
        raise ValueError("must be an ISO 8601 time as a string, e.g. 2026-12-12T13:35:00Z")
    return value


def _in_range_utc(value: datetime) -> datetime:
    if not YEARS[0] <= value.year <= YEARS[1]:
        raise ValueError(f"the year must be {YEARS[0]} to {YEARS[1]}, got {value.year}")
    return value.astimezone(UTC)


UtcTime = Annotated[
    AwareDatetime,
    BeforeValidator(_text_time),
    AfterValidator(_in_range_utc),
    Field(
        description="ISO 8601 with a timezone, e.g. 2026-12-12T13:35:00Z; years 1970 to 2099",
        json_schema_extra={"pattern": _YEAR_PATTERN},
    ),
]
"""A time with its timezone (years 1970 to 2099), converted to UTC."""

StrictFloat = Annotated[float, Field(strict=True)]
"""A JSON number (an integer is one too), never a boolean or a string."""
PositiveFinite = Annotated[float, Field(strict=True, gt=0, allow_inf_nan=False)]
"""A JSON number > 0 (not infinite, not NaN, not a boolean)."""
TemperatureC = Annotated[
    float,
    Field(
        strict=True,
        ge=TEMPERATURE_RANGE_C[0],
        le=TEMPERATURE_RANGE_C[1],
        allow_inf_nan=False,
        description="winding temperature at the start of the test [C], -60 to 200",
        examples=[20.0],
    ),
]
"""A winding temperature [C]: a finite JSON number from -60 to 200."""


def _kt_or_j(known: dict[str, float] | None) -> dict[str, float] | None:
    if known and "Kt" in known and "J" in known:
        raise ValueError("give Kt or J, not both (either one fixes the mechanical scale)")
    return known


_POSITIVE = {"type": "number", "exclusiveMinimum": 0}
Known = Annotated[
    dict[Annotated[str, Field(pattern="^(Ke|Kt|J)$")], PositiveFinite] | None,
    AfterValidator(_kt_or_j),
    WithJsonSchema(
        {
            "anyOf": [
                {
                    "type": "object",
                    "properties": {"Ke": _POSITIVE, "Kt": _POSITIVE, "J": _POSITIVE},
                    "additionalProperties": False,
                    "not": {"required": ["Kt", "J"]},
                },
                {"type": "null"},
            ],
            "description": "known Ke [V s/rad], Kt [N m/A] or J [kg m^2] (Kt and J not both)",
            "examples": [{"Ke": 0.05}],
        }
    ),
]
"""Known motor constants that replace the Kt = Ke assumption."""

Samples = list[StrictFloat | None]


class RecordError(ValueError):
    """A file that is not a readable ``ema.test/1`` record; the message is one line."""


class RecordConstants(BaseModel):
    """Known constants of the actuator."""

    amplifier_gain: PositiveFinite = Field(description="Ag [V/V]")
    gear_ratio: PositiveFinite = Field(description="motor revolutions per screw revolution")
    screw_lead_m: PositiveFinite = Field(description="ballscrew lead [m]")


class RecordSignals(BaseModel):
    """Sampled signals, equal lengths: u [V], i [A], w [rad/s], optional x [m]."""

    model_config = ConfigDict(extra="allow")
    u: Samples
    i: Samples
    w: Samples
    x: Samples | None = None

    def __eq__(self, other: object) -> bool:
        """Equal samples (a parsed record holds arrays: NaN, a null, equals NaN)."""
        if not isinstance(other, RecordSignals):
            return NotImplemented
        mine = {**self.__dict__, **(self.model_extra or {})}
        theirs = {**other.__dict__, **(other.model_extra or {})}
        return mine.keys() == theirs.keys() and all(_same(mine[k], theirs[k]) for k in mine)

    __hash__ = None  # type: ignore[assignment]


def _same(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        return x.shape == y.shape and bool(np.array_equal(x, y, equal_nan=True))
    return a == b


class RecordLimits(BaseModel):
    """Drive limits (an extension of ``ema.test/1``): used by the saturation rules."""

    supply_v: PositiveFinite | None = None
    current_limit_a: PositiveFinite | None = None


class TestRecord(BaseModel):
    """One perturbation test, as uploaded by a gateway (DESIGN.md, ``ema.test/1``)."""

    __test__ = False  # not a pytest test class
    model_config = ConfigDict(extra="allow")
    schema_: Literal["ema.test/1"] = Field(alias="schema")
    test_uid: uuid.UUID
    actuator_id: ActuatorId
    started_at: UtcTime
    sample_rate_hz: Annotated[float, Field(strict=True, allow_inf_nan=False)] | None = None
    constants: RecordConstants
    signals: RecordSignals
    known: Known = None
    limits: RecordLimits | None = None
    temperature_c: TemperatureC | None = None

    def to_json(self) -> dict[str, Any]:
        """The record as a JSON-ready dict (the contract's field names); NaN samples as null."""
        out = self.model_dump(mode="json", by_alias=True, exclude_none=True, exclude={"signals"})
        signals = {}
        for key, vals in {**self.signals.__dict__, **(self.signals.model_extra or {})}.items():
            if isinstance(vals, np.ndarray):
                signals[key] = [None if v != v else v for v in vals.tolist()]
            elif vals is not None:
                signals[key] = vals
        out["signals"] = signals
        return out


def one_line(exc: ValidationError) -> str:
    """A validation error as one line: the first three problems, each with its field."""
    parts = []
    for err in exc.errors()[:3]:
        loc = ".".join(str(p) for p in err["loc"]) or "record"
        loc = loc.replace("schema_", "schema")
        parts.append(f"{loc}: {err['msg'].lower()}")
    more = len(exc.errors()) - 3
    return "; ".join(parts) + (f" (and {more} more)" if more > 0 else "")


def validate_record(data: Any) -> TestRecord:
    """Validate a decoded JSON value with the full model (every sample a ``StrictFloat``).

    `parse_record` uses this only when its fast road is not sure of a record, so that the
    message of a bad record is always this one.

    Raises
    ------
    RecordError
        With a one-line description of what is wrong.
    """
    if not isinstance(data, dict):
        raise RecordError(f"expected a JSON object, got {type(data).__name__}")
    schema = data.get("schema")
    if schema != SCHEMA:
        raise RecordError(f"schema is {schema!r}, expected {SCHEMA!r}")
    try:
        return TestRecord.model_validate(data)
    except ValidationError as exc:
        raise RecordError(one_line(exc)) from None


def parse_record(data: Any) -> TestRecord:
    """Validate a decoded JSON value as a test record; its signals come back as float64 arrays.

    The samples go to numpy in one call per signal (`ema.record_parser`); the message of a
    bad record is that of `validate_record`.

    Raises
    ------
    RecordError
        With a one-line description of what is wrong.
    """
    from ema.record_parser import parse_record_fast  # it builds on this module

    return parse_record_fast(data)


def load_record(path: Path) -> TestRecord:
    """Read and validate a record file (orjson, then `parse_record`); `RecordError` says what is
    wrong in one line."""
    from ema.record_parser import load_record_fast

    return load_record_fast(path)


def analyze_record(
    record: TestRecord, *, keep_model_output: bool = False, thermal: Thermal | None = None
) -> AnalysisResult:
    """Run the analysis of `actuator.identification.analysis.analyze` on a record.

    A record with a ``temperature_c`` gets ``referred``: its parameters at 20 C with the
    actuator's coefficients ``thermal`` (default copper and NdFeB), `actuator.model.thermal.refer`.
    """
    s = record.signals
    limits = record.limits or RecordLimits()
    result = analyze(
        s.u,
        s.i,
        s.w,
        record.sample_rate_hz,
        amplifier_gain=record.constants.amplifier_gain,
        known=record.known,
        supply_v=limits.supply_v,
        current_limit_a=limits.current_limit_a,
        keep_model_output=keep_model_output,
    )
    if record.temperature_c is not None and result.accepted:
        result.referred = refer(result.parameters, result.std, record.temperature_c, thermal)
    return result


def record_from_trajectory(
    traj: Trajectory,
    rate_hz: float,
    *,
    actuator_id: str = "EMA-0001",
    constants: PhysicalConstants | None = None,
    limits: DriveLimits | None = None,
    known: dict[str, float] | None = None,
    started_at: datetime | None = None,
    test_uid: str | None = None,
    temperature_c: float | None = None,
) -> dict[str, Any]:
    """An ``ema.test/1`` record (as a dict) of a simulated test.

    The ``test_uid`` is a UUID derived from the content, so the same simulation gives the same
    record and a different one a different uid; a caller that names its tests otherwise passes
    its own (and skips hashing the signals).
    """
    c = constants or PhysicalConstants()
    signals = {
        "u": [float(v) for v in traj.u],
        "i": [float(v) for v in traj.i],
        "w": [float(v) for v in traj.w],
        "x": [float(v) for v in traj.x],
    }
    body: dict[str, Any] = {
        "schema": SCHEMA,
        "actuator_id": actuator_id,
        "sample_rate_hz": float(rate_hz),
        "constants": {
            "amplifier_gain": c.amplifier_gain,
            "gear_ratio": c.gear_ratio,
            "screw_lead_m": c.screw_lead_m,
        },
        "signals": signals,
    }
    if known:
        body["known"] = dict(known)
    if limits is not None:
        body["limits"] = {"supply_v": limits.supply_v, "current_limit_a": limits.current_limit_a}
    if temperature_c is not None:
        body["temperature_c"] = round(float(temperature_c), 2)
    if test_uid is None:
        digest = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
        test_uid = str(uuid.uuid5(uuid.NAMESPACE_URL, f"ema-sim:{digest}"))
    record = {
        "schema": SCHEMA,
        "test_uid": test_uid,
        "actuator_id": actuator_id,
        "started_at": (started_at or datetime.now(UTC)).astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    record.update(body)
    return record


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write JSON atomically (temporary file, then rename) so no half-written file is left."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, separators=(",", ":")) + "\n", encoding="utf-8")
    tmp.replace(path)

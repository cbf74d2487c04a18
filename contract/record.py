"""The test-record contract ``ema.test/1``: the model and its validation.

Structural problems (not JSON, wrong schema, missing fields) raise `RecordError` with a one-line
message. Problems of the data itself (NaN samples, unequal lengths, a missing sample rate) are
not errors here: the analysis refuses such a record with reasons, as the contract asks. Reading
a record with its signals as arrays is `actuator.identification.record_parser`'s work, analysing
it `actuator.identification.records`'s (this package needs pydantic only).

>>> validate_record({"schema": "ema.test/0"})
Traceback (most recent call last):
    ...
contract.record.RecordError: schema is 'ema.test/0', expected 'ema.test/1'
"""

from __future__ import annotations

import math
import uuid
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

from pydantic import (
    AfterValidator,
    AwareDatetime,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    TypeAdapter,
    ValidationError,
    WithJsonSchema,
    model_validator,
)

from contract.limits import TEMPERATURE_RANGE_C, YEARS
from contract.vocabulary import ACTUATOR_ID_MAX, ACTUATOR_ID_PATTERN, ActuatorId

__all__ = [
    "ACTUATOR_ID_MAX",
    "ACTUATOR_ID_PATTERN",
    "SCHEMA",
    "ActuatorId",
    "Known",
    "PositiveFinite",
    "RecordConstants",
    "RecordError",
    "RecordLimits",
    "RecordSignals",
    "Samples",
    "StrictFloat",
    "TemperatureC",
    "TestRecord",
    "UtcTime",
    "format_time",
    "one_line",
    "read_record_file",
    "validate_as",
    "validate_record",
]

SCHEMA = "ema.test/1"
Model = TypeVar("Model", bound=BaseModel)

_YEAR_PATTERN = r"^(19[7-9][0-9]|20[0-9][0-9])-"


def format_time(value: datetime) -> str:
    """A time as the product writes it in records: ISO 8601 in UTC with ``Z``, the microseconds
    only when there are any.

    >>> from datetime import timedelta, timezone
    >>> format_time(datetime(2026, 12, 12, 14, 35, 0, tzinfo=timezone(timedelta(hours=1))))
    '2026-12-12T13:35:00Z'
    >>> format_time(datetime(2026, 12, 12, 13, 35, 0, 700, tzinfo=UTC))
    '2026-12-12T13:35:00.000700Z'
    """
    return value.astimezone(UTC).isoformat().replace("+00:00", "Z")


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
    """Sampled signals, equal lengths: u [V], i [A], w [rad/s], optional x [m].

    A current-driven test (``"input": "current"``) has ``i_demand`` [A] and ``x`` instead of u.
    """

    model_config = ConfigDict(extra="allow")
    # Required; None only in a current-driven test (TestRecord fills it). The published schema
    # says "array": a null u is refused for every voltage test, and the backend stores no other.
    u: Annotated[Samples | None, WithJsonSchema(TypeAdapter(Samples).json_schema())]
    i_demand: Samples | None = None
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


def _as_floats(values: object) -> list[float] | None:
    """Samples (a list, or an array of a reader that makes them arrays) as floats, NaN for null."""
    listed = values.tolist() if hasattr(values, "tolist") else values
    if not isinstance(listed, list):
        return None
    try:
        return [math.nan if v is None else float(v) for v in listed]
    except (TypeError, ValueError):
        return None


def _same(a: object, b: object) -> bool:
    if hasattr(a, "tolist") or hasattr(b, "tolist"):  # an array: NaN equals NaN (and a null)
        x, y = _as_floats(a), _as_floats(b)
        if x is None or y is None or len(x) != len(y):
            return False
        return all(p == q or (p != p and q != q) for p, q in zip(x, y, strict=True))
    return a == b


class RecordLimits(BaseModel):
    """Drive limits (an extension of ``ema.test/1``): used by the saturation rules."""

    supply_v: PositiveFinite | None = None
    current_limit_a: PositiveFinite | None = None


# What `TestRecord._input_signals` requires of a current-driven test, in the published schema: a
# client (or a generator of test requests) sees that such a record needs i_demand and x.
_CURRENT_NEEDS: dict[str, Any] = {
    "if": {"properties": {"input": {"const": "current"}}, "required": ["input"]},
    "then": {
        "properties": {
            "signals": {
                "properties": {
                    "i_demand": TypeAdapter(Samples).json_schema(),
                    "x": TypeAdapter(Samples).json_schema(),
                },
                "required": ["i_demand", "x"],
            }
        }
    },
}


class TestRecord(BaseModel):
    """One perturbation test, as uploaded by a gateway (``ema.test/1``, docs/api.md)."""

    __test__ = False  # not a pytest test class
    model_config = ConfigDict(extra="allow", json_schema_extra={"allOf": [_CURRENT_NEEDS]})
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
    input: Literal["voltage", "current"] = Field(
        default="voltage",
        description="what the test perturbed: the voltage (u, the six-parameter test) or the "
        "current demand (i_demand, a drive in cyclic synchronous torque: J, D, Coulomb only)",
    )

    @model_validator(mode="before")
    @classmethod
    def _no_u_when_current(cls, data: Any) -> Any:
        signals = data.get("signals") if isinstance(data, dict) else None
        if data.get("input") == "current" and isinstance(signals, dict) and "u" not in signals:
            return {**data, "signals": {**signals, "u": None}}
        return data

    @model_validator(mode="after")
    def _input_signals(self) -> TestRecord:
        s = self.signals
        if self.input == "voltage" and s.u is None:
            raise ValueError('signals.u is required (a test without u says "input": "current")')
        if self.input == "current" and (s.i_demand is None or s.x is None):
            raise ValueError('a test with "input": "current" needs signals.i_demand and signals.x')
        return self

    def to_json(self) -> dict[str, Any]:
        """The record as a JSON-ready dict (the contract's field names); NaN samples as null."""
        out = self.model_dump(mode="json", by_alias=True, exclude_none=True, exclude={"signals"})
        signals = {}
        for key, vals in {**self.signals.__dict__, **(self.signals.model_extra or {})}.items():
            if hasattr(vals, "tolist"):  # an array of the fast reader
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

    `actuator.identification.record_parser.parse_record` (signals as arrays) uses this whenever
    its fast road is not sure of a record, so that the message of a bad record is always this one.

    Raises
    ------
    RecordError
        With a one-line description of what is wrong.
    """
    return validate_as(TestRecord, SCHEMA, data, RecordError)


def validate_as(model: type[Model], schema: str, data: Any, error: type[ValueError]) -> Model:
    """Validate a decoded JSON value as the record ``model`` of ``schema`` (``ema.test/1``,
    ``ema.loop/1``, ...): an object, its ``schema`` first, then the model's fields.

    Raises
    ------
    error
        With a one-line description of what is wrong (`one_line`).
    """
    if not isinstance(data, dict):
        raise error(f"expected a JSON object, got {type(data).__name__}")
    found = data.get("schema")
    if found != schema:
        raise error(f"schema is {found!r}, expected {schema!r}")
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise error(one_line(exc)) from None


def read_record_file(path: Path) -> bytes:
    """The bytes of a record file, checked to be text (`RecordError` says what is wrong in one line).

    Parse them with ``actuator.identification.record_parser.parse_record_bytes``.
    """
    try:
        body = path.read_bytes()
    except OSError as exc:
        raise RecordError(f"cannot read: {exc.strerror or exc}") from None
    try:
        body.decode("utf-8")
    except UnicodeDecodeError:
        raise RecordError("not a text file (expected JSON)") from None
    return body

"""The closed-loop identification record ``ema.loop/1``: reading and validating.

::

    {"schema": "ema.loop/1", "test_uid": "<UUID>", "actuator_id": "EMA-0001",
     "started_at": "2026-12-12T13:35:00Z", "sample_rate_hz": 1000.0,
     "axis": {"force_per_unit": 628.3},
     "signals": {"demand": [...], "x": [...], "x_ref": [...]}}

``demand`` is the signal sent to the drive (for the EMA the current demand [A]), ``x`` the measured
position at the load [m], ``x_ref`` (optional) the position demand [m]; ``axis.force_per_unit`` is
the force at the load per unit of demand [N/unit] (for the EMA ``Kt 2 pi N / lead``). Optional:
``axis.gear_ratio`` and ``axis.screw_lead_m``, the constants a PIP design needs to turn the load
model back into motor speed and position (`ema design-pip --from-loop`).

As with ``ema.test/1``: structural problems (not JSON, wrong schema, missing fields) raise
`LoopRecordError` with a one-line message; problems of the data (NaN, unequal lengths, a constant
demand) are not errors here: the identification refuses such a record with reasons. Building a
record from arrays and identifying it is `actuator.records`'s work.

>>> parse_loop_record([])
Traceback (most recent call last):
    ...
contract.loop_record.LoopRecordError: expected a JSON object, got list
"""

from __future__ import annotations

import json
import uuid
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from contract.record import ActuatorId, PositiveFinite, Samples, StrictFloat, UtcTime, validate_as

__all__ = [
    "LOOP_SCHEMA",
    "LoopAxis",
    "LoopRecord",
    "LoopRecordError",
    "LoopSignals",
    "load_loop_record",
    "parse_loop_record",
]

LOOP_SCHEMA = "ema.loop/1"


class LoopRecordError(ValueError):
    """A file that is not a readable ``ema.loop/1`` record; the message is one line."""


class LoopAxis(BaseModel):
    """Known constants of the axis."""

    model_config = ConfigDict(extra="allow")
    force_per_unit: Annotated[StrictFloat, Field(allow_inf_nan=False)] = Field(
        description="force at the load per unit of the demand [N/unit]"
    )
    gear_ratio: PositiveFinite | None = Field(
        default=None, description="motor revolutions per screw revolution"
    )
    screw_lead_m: PositiveFinite | None = Field(default=None, description="ballscrew lead [m]")


class LoopSignals(BaseModel):
    """Sampled signals: demand [unit of the demand], x [m], optional x_ref [m]."""

    model_config = ConfigDict(extra="allow")
    demand: Samples
    x: Samples
    x_ref: Samples | None = None


class LoopRecord(BaseModel):
    """One closed-loop identification experiment (``ema.loop/1``)."""

    model_config = ConfigDict(extra="allow")
    schema_: Literal["ema.loop/1"] = Field(alias="schema")
    test_uid: uuid.UUID
    actuator_id: ActuatorId
    started_at: UtcTime
    sample_rate_hz: Annotated[float, Field(strict=True, allow_inf_nan=False)] | None = None
    axis: LoopAxis
    signals: LoopSignals

    def to_json(self) -> dict[str, Any]:
        """The record as a JSON-ready dict (the contract's field names)."""
        return self.model_dump(mode="json", by_alias=True, exclude_none=True)


def parse_loop_record(data: Any) -> LoopRecord:
    """Validate a decoded JSON value as an ``ema.loop/1`` record.

    Raises
    ------
    LoopRecordError
        With a one-line description of what is wrong.
    """
    return validate_as(LoopRecord, LOOP_SCHEMA, data, LoopRecordError)


def _reject_constant(name: str) -> None:
    raise ValueError(f"{name} is not valid JSON (strict JSON has no NaN or Infinity)")


def load_loop_record(path: Path) -> LoopRecord:
    """Read and validate a record file (strict JSON); `LoopRecordError` says what is wrong."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise LoopRecordError(f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise LoopRecordError("not a text file (expected JSON)") from None
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise LoopRecordError(f"not JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    except ValueError as exc:
        raise LoopRecordError(f"not JSON: {exc}") from None
    return parse_loop_record(data)

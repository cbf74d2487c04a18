"""The closed-loop identification record ``ema.loop/1``: reading, validating, writing, converting.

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
demand) are not errors here: the identification refuses such a record with reasons.
"""

from __future__ import annotations

import hashlib
import json
import uuid
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from actuator.identification.closed_loop import LoopIdResult, identify_loop
from ema.record import ActuatorId, PositiveFinite, Samples, StrictFloat, UtcTime, one_line

__all__ = [
    "LOOP_SCHEMA",
    "LoopRecord",
    "LoopRecordError",
    "identify_record",
    "load_loop_record",
    "loop_record",
    "parse_loop_record",
    "record_from_emps",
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
    if not isinstance(data, dict):
        raise LoopRecordError(f"expected a JSON object, got {type(data).__name__}")
    schema = data.get("schema")
    if schema != LOOP_SCHEMA:
        raise LoopRecordError(f"schema is {schema!r}, expected {LOOP_SCHEMA!r}")
    try:
        return LoopRecord.model_validate(data)
    except ValidationError as exc:
        raise LoopRecordError(one_line(exc)) from None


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


def identify_record(record: LoopRecord, *, keep_simulated: bool = False) -> LoopIdResult:
    """Run `actuator.identification.closed_loop.identify_loop` on a record."""
    s = record.signals
    return identify_loop(
        s.demand,
        s.x,
        record.sample_rate_hz,
        record.axis.force_per_unit,
        keep_simulated=keep_simulated,
    )


def loop_record(
    demand: Any,
    x: Any,
    rate_hz: float,
    force_per_unit: float,
    *,
    x_ref: Any = None,
    actuator_id: str = "EMA-0001",
    started_at: datetime | None = None,
    gear_ratio: float | None = None,
    screw_lead_m: float | None = None,
    source: str = "ema",
) -> dict[str, Any]:
    """An ``ema.loop/1`` record (as a dict).

    The ``test_uid`` is a UUID derived from the content (and ``source``), so converting the same
    data twice gives the same record: an upload of it is idempotent.
    """
    axis: dict[str, Any] = {"force_per_unit": float(force_per_unit)}
    if gear_ratio is not None:
        axis["gear_ratio"] = float(gear_ratio)
    if screw_lead_m is not None:
        axis["screw_lead_m"] = float(screw_lead_m)
    signals: dict[str, Any] = {
        "demand": [float(v) for v in np.ravel(demand)],
        "x": [float(v) for v in np.ravel(x)],
    }
    if x_ref is not None:
        signals["x_ref"] = [float(v) for v in np.ravel(x_ref)]
    body = {
        "schema": LOOP_SCHEMA,
        "actuator_id": actuator_id,
        "sample_rate_hz": float(rate_hz),
        "axis": axis,
        "signals": signals,
    }
    digest = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
    stamp = (started_at or datetime.now(UTC)).astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    return {
        "schema": LOOP_SCHEMA,
        "test_uid": str(uuid.uuid5(uuid.NAMESPACE_URL, f"{source}:{digest}")),
        "actuator_id": actuator_id,
        "started_at": stamp,
        **{k: v for k, v in body.items() if k not in ("schema", "actuator_id")},
    }


EMPS_STARTED_AT = datetime(2019, 1, 1, tzinfo=UTC)
"""A fixed date for the EMPS record, so that converting it twice gives the same record."""


def record_from_emps(path: Path, *, actuator_id: str = "EMPS") -> dict[str, Any]:
    """The EMPS benchmark's ``DATA_EMPS.mat`` as an ``ema.loop/1`` record.

    ``demand = vir`` [V], ``force_per_unit = gtau`` [N/V], ``x = qm`` [m], ``x_ref = qg`` [m]; the
    rate from the time vector ``t``.

    Raises
    ------
    LoopRecordError
        If the file cannot be read as a MATLAB file with those variables.
    """
    from scipy import io

    try:
        data = io.loadmat(str(path))
    except FileNotFoundError:
        raise LoopRecordError("no such file") from None
    except (OSError, ValueError, TypeError) as exc:
        raise LoopRecordError(f"not a MATLAB .mat file: {exc}") from None
    missing = [k for k in ("t", "qm", "qg", "vir", "gtau") if k not in data]
    if missing:
        raise LoopRecordError(f"not the EMPS record: missing variable(s) {', '.join(missing)}")
    t = np.ravel(data["t"]).astype(float)
    if t.size < 2 or not np.all(np.diff(t) > 0):
        raise LoopRecordError("the time vector t must increase")
    # The mean period over the record (the stored times carry single-precision rounding).
    rate = float(round((t.size - 1) / float(t[-1] - t[0]), 6))
    return loop_record(
        data["vir"],
        data["qm"],
        rate,
        float(np.ravel(data["gtau"])[0]),
        x_ref=data["qg"],
        actuator_id=actuator_id,
        started_at=EMPS_STARTED_AT,
        source="emps",
    )


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write JSON atomically (temporary file, then rename) so no half-written file is left."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, separators=(",", ":"), allow_nan=False) + "\n", encoding="utf-8")
    tmp.replace(path)

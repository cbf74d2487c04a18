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
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from actuator.analysis import AnalysisResult, analyze
from actuator.params import Constants as PhysicalConstants
from actuator.params import DriveLimits
from actuator.simulate import Trajectory

__all__ = ["SCHEMA", "RecordError", "TestRecord", "analyze_record", "load_record", "record_from_trajectory"]

SCHEMA = "ema.test/1"

Samples = list[float | None]


class RecordError(ValueError):
    """A file that is not a readable ``ema.test/1`` record; the message is one line."""


class RecordConstants(BaseModel):
    """Known constants of the actuator."""

    amplifier_gain: float = Field(gt=0, description="Ag [V/V]")
    gear_ratio: float = Field(gt=0, description="motor revolutions per screw revolution")
    screw_lead_m: float = Field(gt=0, description="ballscrew lead [m]")


class RecordSignals(BaseModel):
    """Sampled signals, equal lengths: u [V], i [A], w [rad/s], optional x [m]."""

    model_config = ConfigDict(extra="allow")
    u: Samples
    i: Samples
    w: Samples
    x: Samples | None = None


class RecordLimits(BaseModel):
    """Drive limits (an extension of ``ema.test/1``): used by the saturation rules."""

    supply_v: float | None = Field(default=None, gt=0)
    current_limit_a: float | None = Field(default=None, gt=0)


class TestRecord(BaseModel):
    """One perturbation test, as uploaded by a gateway (DESIGN.md, ``ema.test/1``)."""

    __test__ = False  # not a pytest test class
    model_config = ConfigDict(extra="allow")
    schema_: Literal["ema.test/1"] = Field(alias="schema")
    test_uid: uuid.UUID
    actuator_id: str = Field(min_length=1)
    started_at: datetime
    sample_rate_hz: float | None = None
    constants: RecordConstants
    signals: RecordSignals
    known: dict[str, float] | None = None
    limits: RecordLimits | None = None

    def to_json(self) -> dict[str, Any]:
        """The record as a JSON-ready dict (the contract's field names)."""
        return self.model_dump(mode="json", by_alias=True, exclude_none=True)


def _one_line(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors()[:3]:
        loc = ".".join(str(p) for p in err["loc"]) or "record"
        loc = loc.replace("schema_", "schema")
        parts.append(f"{loc}: {err['msg'].lower()}")
    more = len(exc.errors()) - 3
    return "; ".join(parts) + (f" (and {more} more)" if more > 0 else "")


def parse_record(data: Any) -> TestRecord:
    """Validate a decoded JSON value as a test record.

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
        raise RecordError(_one_line(exc)) from None


def load_record(path: Path) -> TestRecord:
    """Read and validate a record file; `RecordError` says what is wrong in one line."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise RecordError(f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise RecordError("not a text file (expected JSON)") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RecordError(f"not JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    return parse_record(data)


def analyze_record(record: TestRecord, *, keep_model_output: bool = False) -> AnalysisResult:
    """Run the analysis of `actuator.analysis.analyze` on a record."""
    s = record.signals
    limits = record.limits or RecordLimits()
    return analyze(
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

"""Records and arrays: a record's signals into the analysis, a simulation or arrays into a record.

The record contracts themselves (``ema.test/1``, ``ema.loop/1``) live in `contract` and need
pydantic only; this module is their numeric side: it runs `actuator.identification.analysis.analyze`
and `actuator.identification.closed_loop.identify_loop` on validated records, and writes the
records of simulated tests. Pure: no file, network or database.
"""

from __future__ import annotations

import hashlib
import json
import uuid
from datetime import UTC, datetime
from typing import Any

import numpy as np

from actuator.identification.analysis import AnalysisResult, analyze
from actuator.identification.closed_loop import LoopIdResult, identify_loop
from actuator.identification.mechanical import analyze_current_driven
from actuator.model.params import Constants as PhysicalConstants
from actuator.model.params import DriveLimits
from actuator.model.simulate import Trajectory
from actuator.model.thermal import Thermal, refer
from contract.loop_record import LOOP_SCHEMA, LoopRecord
from contract.record import SCHEMA, RecordLimits, TestRecord, format_time

__all__ = ["analyze_record", "identify_record", "loop_record", "record_from_trajectory"]


def analyze_record(
    record: TestRecord, *, keep_model_output: bool = False, thermal: Thermal | None = None
) -> AnalysisResult:
    """Run the analysis of `actuator.identification.analysis.analyze` on a record.

    A record with a ``temperature_c`` gets ``referred``: its parameters at 20 C with the
    actuator's coefficients ``thermal`` (default copper and NdFeB), `actuator.model.thermal.refer`.
    A current-driven record (``"input": "current"``) gets the mechanical-only analysis of
    `actuator.identification.mechanical.analyze_current_driven`.
    """
    s = record.signals
    if record.input == "current":
        assert s.i_demand is not None
        return analyze_current_driven(
            s.i_demand,
            s.x,
            record.sample_rate_hz,
            kt=(record.known or {}).get("Kt"),
            gear_ratio=record.constants.gear_ratio,
            screw_lead_m=record.constants.screw_lead_m,
        )
    assert s.u is not None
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
        "started_at": format_time((started_at or datetime.now(UTC)).replace(microsecond=0)),
    }
    record.update(body)
    return record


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
    stamp = format_time((started_at or datetime.now(UTC)).replace(microsecond=0))
    return {
        "schema": LOOP_SCHEMA,
        "test_uid": str(uuid.uuid5(uuid.NAMESPACE_URL, f"{source}:{digest}")),
        "actuator_id": actuator_id,
        "started_at": stamp,
        **{k: v for k, v in body.items() if k not in ("schema", "actuator_id")},
    }

"""A CiA 402 test's samples as an ``ema.test/1`` record: the same for the live gateway and a log.

The live test (`gateway.cia402.drive_test`) and the reader of its CAN log
(`gateway.cia402.log_reader`) both end here, so a test read back from its frames gives the
record, and the estimates, of the live run.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from typing import Any

import numpy as np

from actuator.identification.record_parser import parse_record
from contract.record import SCHEMA
from gateway.cia402.identity import DriveIdentity

__all__ = ["SampleRows", "drive_record"]

SampleRows = Sequence[Sequence[tuple[int, ...] | None]]
"""Per synchronous TPDO (1: position, velocity; 2: current, demand applied, DC link), per sample,
its raw values or None where the frame was lost."""


def drive_record(
    ident: DriveIdentity,
    objects: tuple[int, int | None],
    demand: Sequence[int],
    rows: SampleRows,
    rate_hz: float,
    started: datetime,
    *,
    repeated: int = 0,
    excitation: dict[str, Any] | None = None,
    temperature_c: float | None = None,
    test_uid: str | None = None,
) -> dict[str, Any]:
    """The record of one test, checked by the record parser.

    Parameters
    ----------
    ident : DriveIdentity
        The drive: identity, scaling, constants, test mode, known parameters.
    objects : (int, int or None)
        The current object in TPDO 2 (0x6078, or 0x6077 torque) and the demand-applied object
        (None when the drive reports none: the demand sent is what it applied).
    demand : sequence of int
        Raw demand sent for each sample (RPDO 1).
    rows : SampleRows
        The samples' TPDO values.
    rate_hz : float
        Sample rate = SYNC rate [Hz].
    started : datetime
        When the test started.
    repeated : int
        Exact duplicate frames dropped.
    excitation : dict, optional
        The record's ``excitation`` block (the design, where known).
    temperature_c : float, optional
        Winding temperature before the test [C].
    test_uid : str, optional
        The record's uid (default: a new uuid4).

    Raises
    ------
    contract.record.RecordError
        When the samples do not make a valid record.
    """
    s = ident.scaling
    current_obj, applied_obj = objects
    n = len(demand)
    pos = [r[0] if r else None for r in rows[0]]
    vel = [r[1] if r else None for r in rows[0]]
    cur = [r[0] if r else None for r in rows[1]]
    applied = [r[1] if r and applied_obj else None for r in rows[1]]
    dc = [r[-1] for r in rows[1] if r]
    lost = [pos[k] is None or cur[k] is None for k in range(n)]
    to_i = s.current_a if current_obj == 0x6078 else s.torque_to_current_a

    def conv(raw: list[int | None], f: Callable[[int], float]) -> list[float | None]:
        return [None if lost[k] or (v := raw[k]) is None else f(int(v)) for k in range(n)]

    # the demand the drive applied: its report where it has one, else the demand sent
    dem = [a if a is not None else demand[k] for k, a in enumerate(applied)]
    signals: dict[str, Any] = {
        "i": conv(cur, to_i),
        "w": conv(vel, s.speed_rad_s),
        "x": conv(pos, s.position_m),
    }
    g = ident.constants.amplifier_gain
    if ident.mode == "voltage":
        signals["u"] = [s.volts(d) / g for d in dem]
    else:
        signals["i_demand"] = [s.torque_to_current_a(d) for d in dem]
    c = ident.constants
    record: dict[str, Any] = {
        "schema": SCHEMA,
        "test_uid": test_uid or str(uuid.uuid4()),
        "actuator_id": ident.actuator_id,
        "started_at": started.astimezone(UTC).isoformat().replace("+00:00", "Z"),
        "sample_rate_hz": float(rate_hz),
        "constants": {"amplifier_gain": g, "gear_ratio": c.gear_ratio, "screw_lead_m": c.screw_lead_m},
        "signals": signals,
        "limits": {
            "supply_v": _mean_dc_link(dc) or ident.supply_v,
            "current_limit_a": ident.current_limit_a,
        },
        "excitation": {**(excitation or {}), "node_id": ident.node_id},
        "drive": {
            "profile": "cia402",
            "mode": ident.mode,
            "vendor_id": ident.vendor_id,
            "product_code": ident.product_code,
            "revision": ident.revision,
            "serial_number": ident.serial_number,
        },
        "capture": {
            "samples": n,
            "lost_samples": sum(lost),
            "frames_lost": sum(lost),
            "repeated_frames": repeated,
        },
    }
    if ident.mode == "cst":
        record["input"] = "current"
    if ident.known:
        record["known"] = dict(ident.known)
    if temperature_c is not None:
        record["temperature_c"] = temperature_c
    parse_record(record)
    return record


def _mean_dc_link(raw_mv: list[int]) -> float | None:
    """The mean DC-link voltage of the test [V] from 0x6079 samples [mV], None without samples."""
    return float(np.mean(raw_mv)) * 1e-3 if raw_mv else None

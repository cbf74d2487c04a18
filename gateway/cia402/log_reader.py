"""CiA 402 tests read back from a raw CAN log (``ema analyze --can-log FILE``).

A log of a test (``ema gateway --profile cia402 --save-can DIR``, or any logger on the bus while
the gateway tests) holds what the live gateway knew: the identity and factor objects it reads by
SDO at the start of every test (`gateway.cia402.identity.IDENTITY_OBJECTS`), the PDO maps and the
mode of operation it writes, the cycle period 0x1006, then one SYNC per sample, each after the
demand (RPDO 1) and answered by TPDO 1 and 2, and the winding temperature it reads after the run.
The SDO transfers are followed (expedited ones: every object the profile reads or writes is at
most 4 bytes), values decoded with the EDS's data types, and the samples slotted as the live
SYNC master does (`gateway.cia402.sync_cycle`): a TPDO belongs to the last SYNC before it, two
different frames in one slot lose the sample, an exact copy is dropped and counted. The record
is then made by the live gateway's own `gateway.cia402.record.drive_record`, so a test read
back gives the live run's samples and estimates.

A sample of a test is a SYNC preceded by the node's RPDO 1 with none of its SDO traffic in
between (the demand the gateway sends for that cycle); the zero demand before the enable and
after the run is always followed by SDO. A run of such SYNCs is one test.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import can
from canopen import ObjectDictionary
from canopen.objectdictionary import ODVariable

from contract.record import RecordError
from gateway.can.canlog import LoggedTest, log_test_uid, open_can_log
from gateway.cia402.drive_config import DriveConfig
from gateway.cia402.drive_test import MAX_LOST_FRACTION
from gateway.cia402.identity import identity_from_objects, with_mode
from gateway.cia402.record import drive_record
from gateway.cia402.vendors import Vendor

__all__ = ["is_cia402_log", "read_frames", "tests_from_cia402_log"]

SYNC = 0x080
MODES = {10: "cst"}  # mode of operation -> test; a vendor's voltage mode is "voltage"


def is_cia402_log(frames: list[can.Message]) -> bool:
    """The log has SYNC and SDO answers: CANopen traffic, not the EMA protocol's (no 0x080 there)."""
    ids = {m.arbitration_id for m in frames if not m.is_error_frame}
    return SYNC in ids and any(0x581 <= i <= 0x5FF for i in ids)


@dataclass
class _Run:
    """One test being read: its slots, from its first sample's SYNC."""

    started: float
    state: dict[tuple[int, int], bytes]  # the SDO values in force at its start
    demand: list[int | None] = field(default_factory=list)  # None: its RPDO did not fit the map
    rows: list[list[tuple[int, ...] | None]] = field(default_factory=lambda: [[], []])
    conflicts: set[int] = field(default_factory=set)
    repeated: int = 0
    emcy: str | None = None
    after: dict[tuple[int, int], bytes] = field(default_factory=dict)  # SDO values after the run


@dataclass
class _Node:
    """What the log says of one node so far."""

    node_id: int
    values: dict[tuple[int, int], bytes] = field(default_factory=dict)
    request: tuple[int, int, int, bytes] | None = None  # command, index, sub, data
    demand: bytes | None = None  # RPDO 1 since the last SYNC, with no SDO after it
    run: _Run | None = None
    done: list[_Run] = field(default_factory=list)


def tests_from_cia402_log(
    frames: list[can.Message], od: ObjectDictionary, vendors: list[Vendor], config: DriveConfig
) -> list[LoggedTest]:
    """Every CiA 402 test in the frames, in the order they started.

    Parameters
    ----------
    frames : list of can.Message
        The log, in time order.
    od : ObjectDictionary
        The drives' EDS (the data types of the objects in the SDO transfers and PDOs).
    vendors, config : list of Vendor, DriveConfig
        The vendor table and the per-actuator config file the live gateway used.
    """
    nodes: dict[int, _Node] = {}

    def node(nid: int) -> _Node:
        return nodes.setdefault(nid, _Node(nid))

    for msg in frames:
        if msg.is_error_frame or msg.is_remote_frame:
            continue
        cob, data = msg.arbitration_id, bytes(msg.data)
        if cob == SYNC:
            for n in nodes.values():
                _sync(n, float(msg.timestamp), od)
        elif 0x601 <= cob <= 0x67F:
            _sdo_request(node(cob - 0x600), data)
        elif 0x581 <= cob <= 0x5FF:
            _sdo_response(node(cob - 0x580), data)
        elif 0x201 <= cob <= 0x27F:
            node(cob - 0x200).demand = data
        elif 0x181 <= cob <= 0x1FF or 0x281 <= cob <= 0x2FF:
            _tpdo(node(cob & 0x7F), 0 if cob < 0x200 else 1, data, od)
        elif 0x081 <= cob <= 0x0FF and cob & 0x7F in nodes:
            _emcy(nodes[cob & 0x7F], data)
    found: list[LoggedTest] = []
    for n in nodes.values():
        _end_run(n)
        found += [_logged(n, run, od, vendors, config) for run in n.done]
    return sorted(found, key=lambda t: t.started)


# --- SDO ------------------------------------------------------------------------------------


def _sdo_request(n: _Node, data: bytes) -> None:
    n.demand = None  # SDO after a demand: that demand was not a cycle's
    if len(data) < 8:
        n.request = None
        return
    ccs = data[0] >> 5
    # initiate download (1) or upload (2): the transfers the profile makes; others are not followed
    size = 4 - (data[0] >> 2 & 0x3) if data[0] & 0x03 == 0x03 else 4  # expedited, size given
    index = int.from_bytes(data[1:3], "little")
    n.request = (ccs, index, data[3], data[4 : 4 + size]) if ccs in (1, 2) else None
    if n.run is not None:
        _end_run(n)


def _sdo_response(n: _Node, data: bytes) -> None:
    req, n.request = n.request, None
    n.demand = None
    if req is None or len(data) < 8 or int.from_bytes(data[1:3], "little") != req[1] or data[3] != req[2]:
        return
    ccs, index, sub, sent = req
    scs = data[0] >> 5
    if ccs == 1 and scs == 3:  # download confirmed: the value written
        value = sent
    elif ccs == 2 and scs == 2 and data[0] & 0x02:  # expedited upload: the value read
        size = 4 - (data[0] >> 2 & 0x3) if data[0] & 0x01 else 4
        value = data[4 : 4 + size]
    else:
        return
    n.values[(index, sub)] = value
    if n.done and n.run is None:  # what the gateway read after the test (its temperature)
        n.done[-1].after.setdefault((index, sub), value)


# --- the samples ----------------------------------------------------------------------------


def _sync(n: _Node, ts: float, od: ObjectDictionary) -> None:
    demand, n.demand = n.demand, None
    if demand is None or not _has_map(n.values, 0x1600):
        _end_run(n)
        return
    if n.run is None:
        n.run = _Run(ts, dict(n.values))
    run = n.run
    values = _decode_map(run.state, 0x1600, demand, od)
    run.demand.append(values[0] if values else None)
    for rows in run.rows:
        rows.append(None)
    if run.demand[-1] is None:  # an RPDO that does not fit its map: the sample is lost
        run.conflicts.add(len(run.demand) - 1)


def _tpdo(n: _Node, which: int, data: bytes, od: ObjectDictionary) -> None:
    run = n.run
    if run is None or not run.demand:
        return
    j = len(run.demand) - 1
    if j in run.conflicts:
        return
    decoded = _decode_map(run.state, 0x1A00 + which, data, od)
    rows = run.rows[which]
    if decoded is None:  # does not fit its map: which sample it was cannot be told, as for two
        _lose(run, j)
        return
    values = tuple(decoded)
    if rows[j] is None:
        rows[j] = values
    elif rows[j] == values:
        run.repeated += 1
    else:  # two frames in one slot: which is which cannot be told (as live)
        _lose(run, j)


def _lose(run: _Run, j: int) -> None:
    """Sample ``j`` is lost, never guessed: its frames are dropped and later ones ignored."""
    run.conflicts.add(j)
    for r in run.rows:
        r[j] = None


def _emcy(n: _Node, data: bytes) -> None:
    code = int.from_bytes(data[0:2], "little") if len(data) >= 2 else 0
    if n.run is not None and code & 0xFF00 and n.run.emcy is None:
        n.run.emcy = f"EMCY 0x{code:04X} during the test"


def _end_run(n: _Node) -> None:
    if n.run is not None:
        n.done.append(n.run)
        n.run = None


def _has_map(state: dict[tuple[int, int], bytes], base: int) -> bool:
    return bool(_uint(state.get((base, 0))))


def _decode_map(
    state: dict[tuple[int, int], bytes], base: int, data: bytes, od: ObjectDictionary | None
) -> list[int] | None:
    """A PDO's values by its map in force (``base`` 0x1600 RPDO 1, 0x1A00/0x1A01 TPDO 1/2);
    None if the frame does not fit the map (shorter than it, or a value the EDS cannot decode)."""
    out: list[int] = []
    bit = 0
    for k in range(1, (_uint(state.get((base, 0))) or 0) + 1):
        entry = _uint(state.get((base, k))) or 0
        index, sub, bits = entry >> 16, entry >> 8 & 0xFF, entry & 0xFF
        if (bit + bits + 7) // 8 > len(data):
            return None
        raw = data[bit // 8 : (bit + bits) // 8]
        bit += bits
        var = _variable(od, index, sub) if od is not None else None
        try:
            value = var.decode_raw(raw) if var is not None else int.from_bytes(raw, "little", signed=True)
            out.append(int(value))
        except Exception:  # canopen's ObjectDictionaryError, struct.error: a size the type does not have
            return None
    return out


def _variable(od: ObjectDictionary, index: int, sub: int) -> ODVariable | None:
    if index not in od:
        return None
    obj = od[index]
    if isinstance(obj, ODVariable):
        return obj
    return obj[sub] if sub in obj else None


def _sdo_value(var: ODVariable, raw: bytes) -> int | None:
    """An SDO value by its EDS type (None: undecodable). An expedited upload answered without
    its size carries 4 bytes: the type's own are taken, as the canopen stack does live."""
    struct_type = var.STRUCT_TYPES.get(var.data_type) if var.data_type is not None else None
    if struct_type is not None and len(raw) > struct_type.size:
        raw = raw[: struct_type.size]
    try:
        return int(var.decode_raw(raw))
    except Exception:  # canopen's ObjectDictionaryError, struct.error: read as absent
        return None


def _uint(raw: bytes | None) -> int | None:
    return int.from_bytes(raw, "little") if raw is not None else None


# --- the record -----------------------------------------------------------------------------


def _logged(
    n: _Node, run: _Run, od: ObjectDictionary, vendors: list[Vendor], config: DriveConfig
) -> LoggedTest:
    """A run as a `LoggedTest`: its record, or why there is none."""
    state = run.state

    def read(index: int, sub: int | None = None, after: bool = False) -> int | None:
        raw = (run.after if after else state).get((index, sub or 0))
        if raw is None:
            return None
        var = _variable(od, index, sub or 0)
        return _sdo_value(var, raw) if var is not None else int.from_bytes(raw, "little")

    out = LoggedTest(n.node_id, None, run.started)
    try:
        ident = identity_from_objects(read, n.node_id, vendors, config)
    except ValueError as exc:
        out.failure = (
            f"{exc} in the log: a test's log holds the drive's identity objects (0x1018, 0x6091, "
            "0x6092, 0x6075, 0x6073) from this gateway version on"
        )
        return out
    out.actuator_id = ident.actuator_id
    mode_code = read(0x6060)
    mode = MODES.get(mode_code or 0) or ("voltage" if mode_code == ident.vendor.voltage_mode else None)
    problem = ident.refused or (None if mode else f"mode of operation {mode_code} is not a test mode")
    period_us = read(0x1006)
    if problem is None and not period_us:
        problem = "the log lacks the cycle period 0x1006, which gives the sample rate"
    lost = sum(1 for j in range(len(run.demand)) if any(r[j] is None for r in run.rows))
    unknown = [j for j, d in enumerate(run.demand) if d is None]
    if problem is None and unknown:
        problem = (
            f"the demand (RPDO 1) of sample {unknown[0]} does not fit its map in the log: "
            "the excitation of the test is not known"
        )
    if problem is None and run.emcy:
        problem = run.emcy
    if problem is None and lost > MAX_LOST_FRACTION * len(run.demand):
        problem = (
            f"{lost} of {len(run.demand)} samples lost: more than the "
            f"{100 * MAX_LOST_FRACTION:g} % a test may lose"
        )
    if problem is not None:
        out.failure = problem
        return out
    assert mode is not None and period_us
    ident = with_mode(ident, mode, config)
    current_obj = _first_mapped(state, 0x1A01)
    applied = _nth_mapped(state, 0x1A01, 2) if (_uint(state.get((0x1A01, 0))) or 0) > 2 else None
    try:
        out.record = drive_record(
            ident,
            (current_obj or 0x6078, applied),
            [d for d in run.demand if d is not None],
            run.rows,
            1e6 / period_us,
            datetime.fromtimestamp(run.started, UTC),
            repeated=run.repeated,
            excitation={"from_can_log": True},
            temperature_c=_temperature(ident.vendor, read),
            test_uid=log_test_uid("ema-cia402-log", ident.actuator_id, run.started, run.demand, run.rows),
        )
    except RecordError as exc:
        out.failure = f"the test cannot be written as a record: {exc}"
    return out


def _first_mapped(state: dict[tuple[int, int], bytes], base: int) -> int | None:
    return _nth_mapped(state, base, 1)


def _nth_mapped(state: dict[tuple[int, int], bytes], base: int, k: int) -> int | None:
    entry = _uint(state.get((base, k)))
    return entry >> 16 if entry else None


def _temperature(vendor: Vendor, read: Any) -> float | None:
    if vendor.winding_temperature is None:
        return None
    raw = read(vendor.winding_temperature, None, True)  # read by the gateway after the run
    if raw is None:
        return None
    t = float(raw) * vendor.celsius_per_unit
    return t if -60.0 <= t <= 200.0 else None


def read_frames(path: Path) -> list[can.Message]:
    """A log's frames in time order; ValueError in one line if it cannot be read."""
    log = open_can_log(path)
    try:
        with log:
            frames = list(log)
    except Exception as exc:  # a damaged file: python-can raises its parsers' own errors
        raise ValueError(f"the CAN log is damaged: {exc}") from None
    return sorted(frames, key=lambda m: m.timestamp)

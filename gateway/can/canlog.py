"""Raw CAN logs of perturbation tests: written per test by the gateway, read back offline.

A log holds plain frames in a python-can format (``.blf`` or ``.asc``, readable by Vector tools
and most CAN loggers), so a test recorded on a real bus by any standard logger can be analysed
offline: `tests_from_log` decodes the frames with the DBC and assembles every test it finds with
the same integrity checks as the live gateway (`gateway.can.TestAssembly`, and its
time-outs, `gateway.can.check_timeouts`, on the log's timestamps). A test needs the node's
Identity and Constants frames (and KnownParameters from protocol version 2) somewhere before its
end (the gateway puts them at the head of each log it writes; a standard logger catches them
when the gateway asks for them, at start and every ten seconds).

Each test stands alone: a node whose identity breaks the rules, a malformed frame, a test cut
short cost that test only, with its reason; the other tests of the log are still read. Only a
file python-can cannot parse is refused as a whole. Where offline differs from live: the
time-outs run on the frames' timestamps rather than the gateway's clock (a gateway that stalled
live may have timed out a test that the log shows in time, and a log whose timestamps are all 0
or from two clocks has no time-outs); an attempt is one test (no retries); a bus error is an
error frame in the log (controller errors that a logger does not record are not seen).
"""

from __future__ import annotations

import copy
import hashlib
import json
import uuid
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import can

from contract.atomic import write_with
from contract.record import RecordError
from gateway.can import protocol as wire
from gateway.can.assembly import TestAssembly, build_record
from gateway.can.capture import TEMPERATURE_FRESH_S, Timeouts, check_timeouts
from gateway.can.identity import IDENTITY_KINDS, NodeIdentity, missing_parts
from gateway.can.protocol import Protocol
from gateway.can.testplan import TestPlan

__all__ = ["LOG_FORMATS", "LoggedTest", "log_test_uid", "open_can_log", "tests_from_log", "write_can_log"]

LOG_FORMATS = ("blf", "asc")


def open_can_log(path: Path) -> Any:
    """python-can's reader of the log at ``path`` (by its suffix); ValueError in one line if none can."""
    try:
        return can.LogReader(path)
    except (ValueError, NotImplementedError) as exc:  # an unknown suffix; a reader not installed
        raise ValueError(f"not a CAN log python-can can read: {exc}") from None
    except OSError as exc:
        raise ValueError(f"cannot read: {exc.strerror or exc}") from None
    except Exception as exc:  # a reader that parses a header on opening (BLF: struct.error, ...)
        raise ValueError(f"the CAN log is damaged: {exc}") from None


def log_test_uid(source: str, *parts: Any) -> str:
    """The uid of a test read from a log, from what the log holds of it (JSON-able ``parts``):
    the same log gives the same uid, so re-analysing or re-uploading it is idempotent."""
    digest = hashlib.sha256(json.dumps(list(parts), separators=(",", ":")).encode()).hexdigest()
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"{source}:{digest}"))


def write_can_log(path: Path, frames: list[can.Message]) -> Path:
    """Write frames to a python-can log chosen by the suffix (atomically: all frames or no file)."""

    def write(tmp: Path) -> None:
        with can.Logger(tmp) as writer:
            for msg in frames:
                # One bus per log: the channel is left out (a virtual bus's channel is a free-form
                # name, which BLF would try to read as a channel number).
                out = copy.copy(msg)
                out.channel = None
                writer.on_message_received(out)

    return write_with(path, write)


@dataclass
class LoggedTest:
    """One test found in a log: its record, or why there is none.

    Attributes
    ----------
    node_id : int
        The node that ran it.
    actuator_id : str or None
        From the node's Identity, when the log has it.
    started : float
        Timestamp of its TestCommand [s, the log's clock].
    record : dict or None
        The ``ema.test/1`` record of a complete, intact test.
    failure : str or None
        Otherwise, why not.
    """

    __test__ = False
    node_id: int
    actuator_id: str | None
    started: float
    record: dict[str, Any] | None = None
    failure: str | None = None


@dataclass
class _Open:
    plan: TestPlan
    assembly: TestAssembly
    started: float
    last: float
    temperature_before: float | None = None
    temperature_during: float | None = None


@dataclass
class _Reader:
    proto: Protocol
    timeouts: Timeouts = field(default_factory=Timeouts)
    parts: dict[int, dict[str, wire.Payload]] = field(default_factory=dict)
    malformed: dict[int, dict[str, str]] = field(default_factory=dict)
    open: dict[int, _Open] = field(default_factory=dict)
    found: list[LoggedTest] = field(default_factory=list)
    temperatures: dict[int, tuple[float, float] | None] = field(default_factory=dict)

    def frame(self, msg: can.Message) -> None:
        ts = float(msg.timestamp)
        self._check_time(ts)
        if msg.is_error_frame:
            for t in self.open.values():
                t.assembly.fail("a bus error frame during the test")
            self._close_finished()
            return
        try:
            d = self.proto.decode(msg)
        except wire.FrameError as exc:
            self._malformed(exc, ts)
            return
        if d is None or d.node is None:
            return
        self._payload(d.node, d.payload, ts)

    def _check_time(self, now: float) -> None:
        """The live gateway's time-outs, on the log's clock."""
        for t in self.open.values():
            check_timeouts(t.assembly, self.timeouts, t.started, t.last, now)
        self._close_finished()

    def _close_finished(self) -> None:
        for node in [n for n, t in self.open.items() if t.assembly.finished]:
            self._close(node)

    def _malformed(self, exc: wire.FrameError, ts: float) -> None:
        node, kind = exc.node, exc.kind
        if node is None or kind is None:
            return  # a broadcast: nothing a test needs
        if kind in ("TestData", "TestEnd"):
            if node in self.open:
                self.open[node].assembly.fail(str(exc))
                self._close(node)
        elif kind in IDENTITY_KINDS:
            self.malformed.setdefault(node, {})[kind] = str(exc)
        elif kind == "TestCommand":
            ident = self._identity(node)
            self.found.append(
                LoggedTest(
                    node,
                    ident.actuator_id if ident else None,
                    ts,
                    failure=f"{exc}: a test it may have started cannot be read",
                )
            )
        # a malformed heartbeat, demand or feedback frame: nothing a test needs

    def _payload(self, node: int, p: wire.Payload, ts: float) -> None:
        if p.KIND in IDENTITY_KINDS:
            self.parts.setdefault(node, {})[p.KIND] = p
            self.malformed.get(node, {}).pop(p.KIND, None)
        elif isinstance(p, wire.TestCommand) and p.command == wire.Command.START:
            if node in self.open:
                self.open[node].assembly.fail("a new test started before this one ended")
                self._close(node)
            plan = TestPlan.from_command(p)
            self.open[node] = _Open(
                plan, TestAssembly(plan, self.proto), ts, ts, self._fresh_temperature(node, ts)
            )
        elif isinstance(p, wire.Temperature):
            ok = p.sensor != wire.TemperatureSensor.NONE and not self.proto.out_of_range(p)
            self.temperatures[node] = (round(p.winding, 1), ts) if ok else None
            if ok and node in self.open and self.open[node].temperature_during is None:
                self.open[node].temperature_during = round(p.winding, 1)  # sent as the test started
        elif isinstance(p, wire.TestData | wire.TestEnd) and node in self.open:
            t = self.open[node]
            t.last = ts
            t.assembly.add(p, ts)
            if t.assembly.finished:
                self._close(node)

    def _fresh_temperature(self, node: int, ts: float) -> float | None:
        """The node's temperature heard at most `TEMPERATURE_FRESH_S` before ``ts`` (as the gateway)."""
        seen = self.temperatures.get(node)
        return seen[0] if seen is not None and ts - seen[1] <= TEMPERATURE_FRESH_S else None

    def _close(self, node: int) -> None:
        t = self.open.pop(node)
        ident = self._identity(node)
        found = LoggedTest(node, ident.actuator_id if ident else None, t.started)
        a = t.assembly
        if a.error is None and a.end is None:
            n = len(a.rows)
            a.fail(f"the log ends before the test does ({n} of {t.plan.n_samples} samples)")
        if a.error is not None:
            found.failure = a.error.reason
        elif ident is None:
            found.failure = self._why_no_identity(node)
        elif ident.refused is not None:
            found.failure = f"{ident.actuator_id} is not tested: {ident.refused}"
        else:
            try:
                found.record = _record(ident, t, a)
            except RecordError as exc:
                found.failure = f"the test cannot be written as a record: {exc}"
        self.found.append(found)

    def _identity(self, node: int) -> NodeIdentity | None:
        return NodeIdentity.from_parts(node, self.parts.get(node, {}), self.proto)

    def _why_no_identity(self, node: int) -> str:
        missing = missing_parts(self.parts.get(node, {}))
        bad = self.malformed.get(node, {})
        reasons = [bad[k] for k in missing if k in bad]
        absent = [k for k in missing if k not in bad]
        if absent:
            reasons.append(f"the log has no {' and '.join(absent)} frame(s) of node {node}")
        return "; ".join(reasons) + ": the actuator and its constants are unknown"


def _record(ident: NodeIdentity, t: _Open, a: TestAssembly) -> dict[str, Any]:
    signals = a.signals()
    started_at = datetime.fromtimestamp(t.started, UTC)
    return build_record(
        ident,
        t.plan,
        signals,
        started_at,
        test_uid=log_test_uid("ema-canlog", ident.actuator_id, t.started, signals),
        capture=a.report(),
        temperature_c=t.temperature_during if t.temperature_during is not None else t.temperature_before,
    )


def tests_from_log(
    path: Path, proto: Protocol | None = None, timeouts: Timeouts | None = None
) -> list[LoggedTest]:
    """Every perturbation test in a CAN log, in the order they started.

    Parameters
    ----------
    path : Path
        A python-can log (``.blf``, ``.asc``, ``.log``, ``.csv``, ...).
    proto : Protocol, optional
        The protocol (default: the package's ``ema.dbc``).
    timeouts : Timeouts, optional
        The live gateway's time-outs, applied on the log's timestamps (default: the gateway's).

    Raises
    ------
    ValueError
        One line, if the file cannot be read as a CAN log.
    """
    reader = _Reader(proto or Protocol.load(), timeouts or Timeouts())
    log = open_can_log(path)
    with log:
        frames = iter(log)
        while True:
            try:
                msg = next(frames)
            except StopIteration:
                break
            except Exception as exc:  # a damaged file: python-can raises its parsers' own errors
                raise ValueError(f"the CAN log is damaged: {exc}") from None
            reader.frame(msg)  # what the frames say is the tests' business, not the file's
    for node in list(reader.open):
        reader._close(node)
    return sorted(reader.found, key=lambda t: t.started)

"""Raw CAN logs of perturbation tests: written per test by the gateway, read back offline.

A log holds plain frames in a python-can format (``.blf`` or ``.asc``, readable by Vector tools
and most CAN loggers), so a test recorded on a real bus by any standard logger can be analysed
offline: `tests_from_log` decodes the frames with the DBC and assembles every test it finds with
the same integrity checks as the live gateway (`gateway.capture.TestAssembly`). A test needs the
node's Identity and Constants frames somewhere before its end (the gateway puts them at the head
of each log it writes; a standard logger catches them when the gateway asks for them, at start
and every ten seconds).
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import uuid
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import can

from gateway import protocol as wire
from gateway.capture import NodeIdentity, TestAssembly, TestPlan, build_record
from gateway.protocol import Protocol

__all__ = ["LOG_FORMATS", "LoggedTest", "tests_from_log", "write_can_log"]

LOG_FORMATS = ("blf", "asc")


def write_can_log(path: Path, frames: list[can.Message]) -> Path:
    """Write frames to a python-can log chosen by the suffix (atomically: all frames or no file)."""
    tmp = path.with_name(f".tmp-{path.name}")
    with can.Logger(tmp) as writer:
        for msg in frames:
            # One bus per log: the channel is left out (a virtual bus's channel is a free-form
            # name, which BLF would try to read as a channel number).
            out = copy.copy(msg)
            out.channel = None
            writer.on_message_received(out)
    os.replace(tmp, path)
    return path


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


@dataclass
class _Reader:
    proto: Protocol
    idents: dict[int, wire.Identity] = field(default_factory=dict)
    consts: dict[int, wire.Constants] = field(default_factory=dict)
    open: dict[int, _Open] = field(default_factory=dict)
    found: list[LoggedTest] = field(default_factory=list)

    def frame(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            for t in self.open.values():
                t.assembly.fail("a bus error frame during the test")
            return
        try:
            d = self.proto.decode(msg)
        except wire.FrameError as exc:
            node = msg.arbitration_id & 0xF
            if node in self.open:
                self.open[node].assembly.fail(str(exc))
            return
        if d is None or d.node is None:
            return
        self._payload(d.node, d.payload, float(msg.timestamp))

    def _payload(self, node: int, p: wire.Payload, ts: float) -> None:
        if isinstance(p, wire.Identity):
            self.idents[node] = p
        elif isinstance(p, wire.Constants):
            self.consts[node] = p
        elif isinstance(p, wire.TestCommand) and p.command == wire.Command.START:
            if node in self.open:
                self.open[node].assembly.fail("a new test started before this one ended")
                self._close(node)
            plan = TestPlan.from_command(p)
            self.open[node] = _Open(plan, TestAssembly(plan, self.proto), ts)
        elif isinstance(p, wire.TestData | wire.TestEnd) and node in self.open:
            self.open[node].assembly.add(p)
            if self.open[node].assembly.finished:
                self._close(node)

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
            found.failure = (
                f"the log has no Identity and Constants frames of node {node}: "
                "the actuator and its constants are unknown"
            )
        else:
            found.record = _record(ident, t, a)
        self.found.append(found)

    def _identity(self, node: int) -> NodeIdentity | None:
        if node in self.idents and node in self.consts:
            return NodeIdentity.from_frames(node, self.idents[node], self.consts[node])
        return None


def _record(ident: NodeIdentity, t: _Open, a: TestAssembly) -> dict[str, Any]:
    signals = a.signals()
    started_at = datetime.fromtimestamp(t.started, UTC)
    # The same log gives the same uid: re-analysing or re-uploading it is idempotent.
    digest = hashlib.sha256(
        json.dumps([ident.actuator_id, t.started, signals], separators=(",", ":")).encode()
    ).hexdigest()
    uid = str(uuid.uuid5(uuid.NAMESPACE_URL, f"ema-canlog:{digest}"))
    return build_record(ident, t.plan, signals, started_at, test_uid=uid)


def tests_from_log(path: Path, proto: Protocol | None = None) -> list[LoggedTest]:
    """Every perturbation test in a CAN log, in the order they started.

    Parameters
    ----------
    path : Path
        A python-can log (``.blf``, ``.asc``, ``.log``, ``.csv``, ...).
    proto : Protocol, optional
        The protocol (default: the package's ``ema.dbc``).

    Raises
    ------
    ValueError
        One line, if the file cannot be read as a CAN log.
    """
    reader = _Reader(proto or Protocol.load())
    try:
        log = can.LogReader(path)
    except ValueError as exc:
        raise ValueError(f"not a CAN log python-can can read: {exc}") from None
    except OSError as exc:
        raise ValueError(f"cannot read: {exc.strerror or exc}") from None
    try:
        with log:
            for msg in log:
                reader.frame(msg)
    except Exception as exc:  # a damaged file: python-can raises its parsers' own errors
        raise ValueError(f"the CAN log is damaged: {exc}") from None
    for node in list(reader.open):
        reader._close(node)
    return sorted(reader.found, key=lambda t: t.started)

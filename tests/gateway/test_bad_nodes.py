"""What one node's bad frames may cost: that node's tests, with a reason; never the gateway.

A third-party node written from the DBC can send a raw 0 where the record needs a positive
constant, speak another protocol version, send a frame with the wrong length, or end a test with
another seed. Between simulated nodes and the gateway a tamper turns good frames into such
frames. Oracles: the other nodes' records (complete, as in `test_capture`), the one failure line
each refused node gets, and, offline, the same verdicts from a CAN log of the bus.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import pytest

from ema.cli import main
from gateway.can import TestPlan, canlog
from gateway.can import protocol as wire
from gateway.can.canlog import write_can_log
from gateway.can.protocol import Protocol
from gateway.service import ServiceConfig
from tests.gateway.conftest import Rig, Tamper, quiet_node

PROTO = Protocol.load()
PLAN = TestPlan(duration_s=0.5, rate_hz=1000.0)


def _config(**kw: Any) -> ServiceConfig:
    return ServiceConfig(**{"plan": PLAN, "test_every_s": 3600.0, "identify_every_s": 1.0, **kw})


def rewrite(kind: str, node: int, **fields: Any) -> Tamper:
    """Frames of ``kind`` from ``node`` with fields replaced, sent unchecked (as a foreign node would)."""

    def tamper(msg: can.Message, d: wire.Decoded | None) -> list[can.Message]:
        if d is not None and d.node == node and d.payload.KIND == kind:
            payload = dataclasses.replace(d.payload, **fields)  # type: ignore[type-var]
            return [PROTO.encode(payload, node, timestamp=msg.timestamp, check=False)]
        return [msg]

    return tamper


def truncate(kind: str, node: int, dlc: int, when: Callable[[], bool] = lambda: True) -> Tamper:
    """Frames of ``kind`` from ``node`` cut to ``dlc`` bytes (while ``when()``)."""
    frame_id = PROTO.frame_id(kind, node)

    def tamper(msg: can.Message, d: wire.Decoded | None) -> list[can.Message]:
        if msg.arbitration_id == frame_id and when():
            return [
                can.Message(
                    arbitration_id=frame_id,
                    data=bytes(msg.data[:dlc]),
                    is_extended_id=False,
                    timestamp=msg.timestamp,
                )
            ]
        return [msg]

    return tamper


def _commands_to(rig: Rig, node: int) -> int:
    return sum(1 for m in rig.sent if m.arbitration_id == PROTO.frame_id("TestCommand", node))


def _record_ids(rig: Rig) -> list[str]:
    return sorted(str(r["actuator_id"]) for r in rig.service.records)


@pytest.mark.parametrize(
    ("kind", "field", "reason"),
    [
        (
            "Constants",
            "amplifier_gain",
            "the Constants frame of node 1 is out of range: AmplifierGain 0 (the DBC allows 0.001 to 65.535)",
        ),
        (
            "Constants",
            "gear_ratio",
            "the Constants frame of node 1 is out of range: GearRatio 0 (the DBC allows 0.01 to 655.35)",
        ),
        (
            "Constants",
            "screw_lead",
            "the Constants frame of node 1 is out of range: ScrewLead 0 (the DBC allows 1e-06 to 0.065535)",
        ),
        (
            "Identity",
            "supply_voltage",
            "the Identity frame of node 1 is out of range: SupplyVoltage 0 (the DBC allows 0.5 to 127.5)",
        ),
        (
            "Identity",
            "current_limit",
            "the Identity frame of node 1 is out of range: CurrentLimit 0 (the DBC allows 0.25 to 63.75)",
        ),
        (
            "Identity",
            "control_rate",
            "the Identity frame of node 1 is out of range: ControlRate 0 (the DBC allows 10 to 2550)",
        ),
    ],
)
def test_a_zero_constant_costs_that_node_its_test_and_nothing_else(
    rig_factory: Callable[..., Rig], kind: str, field: str, reason: str
) -> None:
    rig = rig_factory([quiet_node(0), quiet_node(1), quiet_node(2)], config=_config())
    rig.bridge.up = rewrite(kind, 1, **{field: 0.0})
    rig.run(6.0, until=lambda: len(rig.service.records) == 2)
    rig.run(2.5)  # the gateway asks for identities every second: the refusal is not repeated
    assert _record_ids(rig) == ["EMA-0001", "EMA-0003"]  # the other actuators are tested
    assert rig.service.attempt_failures == []
    (failure,) = rig.spool.failures()
    assert failure["actuator_id"] == "EMA-0002" and failure["reason"] == reason
    assert _commands_to(rig, 1) == 0  # never excited
    st = rig.service.nodes[1]
    assert st.identity is not None and st.identity.refused == reason and st.failures == 1
    # the node is corrected (its frames are good again): it is found and tested
    rig.bridge.up = None
    rig.run(4.0, until=lambda: len(rig.service.records) == 3)
    assert _record_ids(rig) == ["EMA-0001", "EMA-0002", "EMA-0003"]


def test_a_refused_node_in_once_mode_counts_once_and_once_ends(rig_factory: Callable[..., Rig]) -> None:
    rig = rig_factory([quiet_node(0), quiet_node(1)], config=_config(test_every_s=None))
    rig.bridge.up = rewrite("Constants", 1, gear_ratio=0.0)
    rig.run(1.0, until=lambda: all(s.identity is not None for s in rig.service.nodes.values()))
    rig.service.start_once()
    rig.run(5.0, until=lambda: rig.service.once_done)
    assert rig.service.once_done and _record_ids(rig) == ["EMA-0001"]
    assert [s.failures for s in rig.service.nodes.values()] == [0, 1]
    assert len(rig.spool.failures()) == 1


def test_an_unsupported_protocol_version_is_said_once_and_version_1_still_works(
    rig_factory: Callable[..., Rig], caplog: pytest.LogCaptureFixture
) -> None:
    nodes = [quiet_node(0, protocol_version=1), quiet_node(1)]
    rig = rig_factory(nodes, config=_config())
    rig.bridge.up = rewrite("Identity", 1, protocol_version=3)
    with caplog.at_level(logging.INFO, logger="gateway"):
        rig.run(6.0, until=lambda: len(rig.service.records) == 1)
        rig.run(3.0)
    reason = "node 1 speaks protocol version 3; this gateway reads versions 1 and 2"
    assert _record_ids(rig) == ["EMA-0001"]  # version 1: no KnownParameters frame, found and tested
    said = [r.getMessage() for r in caplog.records if "is not tested" in r.getMessage()]
    assert said == [f"EMA-0002 (node 1) is not tested: {reason}"]
    assert [f["reason"] for f in rig.spool.failures()] == [reason]


def test_known_parameters_travel_into_the_record_and_both_kt_and_j_are_refused(
    rig_factory: Callable[..., Rig],
) -> None:
    nodes = [
        quiet_node(0, known_ke=0.05, known_kt=0.052),
        quiet_node(1, known_j=1.05e-4),
        quiet_node(2, known_kt=0.05, known_j=1e-4),
    ]
    rig = rig_factory(nodes, config=_config())
    rig.run(6.0, until=lambda: len(rig.service.records) == 2)
    by_id = {r["actuator_id"]: r for r in rig.service.records}
    assert by_id["EMA-0001"]["known"] == {"Ke": 0.05, "Kt": 0.052}
    assert by_id["EMA-0002"]["known"] == {"J": 1.05e-4}
    (failure,) = rig.spool.failures()
    assert failure["actuator_id"] == "EMA-0003"
    assert failure["reason"] == (
        "the known parameters of node 2 cannot be used: "
        "known: give Kt or J, not both (either one fixes the mechanical scale)"
    )


def test_a_malformed_heartbeat_mid_test_spoils_nothing(
    rig_factory: Callable[..., Rig], caplog: pytest.LogCaptureFixture
) -> None:
    rig = rig_factory([quiet_node(0)], config=_config())
    testing = lambda: rig.service.nodes.get(0) is not None and rig.service.nodes[0].capture is not None  # noqa: E731
    rig.bridge.up = truncate("Heartbeat", 0, 3, when=testing)
    with caplog.at_level(logging.WARNING, logger="gateway"):
        rig.run(4.0, until=lambda: bool(rig.service.records))
    assert rig.service.attempt_failures == [] and len(rig.service.records) == 1
    said = [r.getMessage() for r in caplog.records if "malformed" in r.getMessage()]
    assert said == [
        "EMA-0001 (node 0): Heartbeat frame of node 0 malformed: DLC 3, expected 8 "
        "(Heartbeat_N00, 0x700); dropped"
    ]


def test_a_malformed_test_data_frame_spoils_the_attempt_with_its_reason(
    rig_factory: Callable[..., Rig],
) -> None:
    rig = rig_factory([quiet_node(0)], config=_config())
    cut = {"n": 0}

    def once() -> bool:
        cut["n"] += 1
        return cut["n"] == 100

    rig.bridge.up = truncate("TestData", 0, 5, when=once)
    rig.run(6.0, until=lambda: bool(rig.service.records))
    assert rig.service.attempt_failures == [
        ("EMA-0001", "TestData frame of node 0 malformed: DLC 5, expected 8 (TestData_N00, 0x280)")
    ]
    assert len(rig.service.records) == 1  # the retry


def test_an_end_frame_with_another_seed_is_refused(rig_factory: Callable[..., Rig]) -> None:
    rig = rig_factory([quiet_node(0)], config=_config())
    first = {"done": False}

    def tamper(msg: can.Message, d: wire.Decoded | None) -> list[can.Message]:
        if d is not None and isinstance(d.payload, wire.TestEnd) and not first["done"]:
            first["done"] = True
            bad = dataclasses.replace(d.payload, seed=(d.payload.seed + 1) % 4096)
            return [PROTO.encode(bad, 0, timestamp=msg.timestamp)]
        return [msg]

    rig.bridge.up = tamper
    rig.run(6.0, until=lambda: bool(rig.service.records))
    ((who, reason),) = rig.service.attempt_failures
    assert who == "EMA-0001" and reason.startswith("the node's TestEnd echoes seed ")
    assert reason.endswith(": it is not this test's end")


# --- offline: the same verdicts from a log of the bus -----------------------------------------


class Recorder:
    """A logger on the bus: every frame both ways, stamped with one clock (the rig's)."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.frames: list[can.Message] = []

    def __call__(self, msg: can.Message, d: wire.Decoded | None) -> list[can.Message]:
        out = can.Message(
            arbitration_id=msg.arbitration_id,
            data=bytes(msg.data),
            is_extended_id=False,
            timestamp=self.rig.clock.monotonic(),
        )
        self.frames.append(out)
        return [msg]


def _bus_log(rig_factory: Callable[..., Rig]) -> list[can.Message]:
    """Frames of three nodes each tested once, as a logger on the bus records them."""
    # 1 s tests: the shortest the analysis takes
    rig = rig_factory([quiet_node(0), quiet_node(1), quiet_node(2)], config=_config(plan=TestPlan(1.0)))
    rec = Recorder(rig)
    rig.bridge.up = rig.bridge.down = rec
    rig.run(8.0, until=lambda: len(rig.service.records) == 3)
    rig.run(0.05)
    return rec.frames


def _with(frames: list[can.Message], kind: str, node: int, **fields: Any) -> list[can.Message]:
    out = []
    fid = PROTO.frame_id(kind, node)
    for m in frames:
        if m.arbitration_id == fid:
            d = PROTO.decode(m)
            assert d is not None
            m = PROTO.encode(
                dataclasses.replace(d.payload, **fields), node, timestamp=m.timestamp, check=False
            )  # type: ignore[type-var]
        out.append(m)
    return out


def _data_index(frames: list[can.Message], node: int) -> list[int]:
    fid = PROTO.frame_id("TestData", node)
    return [n for n, m in enumerate(frames) if m.arbitration_id == fid]


def test_offline_a_bad_node_costs_its_test_and_the_others_are_still_read(
    rig_factory: Callable[..., Rig], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    frames = _with(_bus_log(rig_factory), "Constants", 1, gear_ratio=0.0)
    # node 0: a heartbeat of the wrong length mid-test; node 2: one TestData frame lost
    hb = PROTO.frame_id("Heartbeat", 0)
    mid = _data_index(frames, 0)[200]
    k = next(n for n in range(mid, len(frames)) if frames[n].arbitration_id == hb)
    frames[k] = can.Message(
        arbitration_id=hb, data=bytes(3), is_extended_id=False, timestamp=frames[k].timestamp
    )
    del frames[_data_index(frames, 2)[123]]
    path = write_can_log(tmp_path / "bus.blf", frames)
    found = {t.node_id: t for t in canlog.tests_from_log(path)}
    assert sorted(found) == [0, 1, 2]
    assert found[0].failure is None and found[0].record is not None
    assert found[1].record is None and found[1].failure == (
        "EMA-0002 is not tested: the Constants frame of node 1 is out of range: "
        "GearRatio 0 (the DBC allows 0.01 to 655.35)"
    )
    r2 = found[2].record
    assert found[2].failure is None and r2 is not None
    assert [n for n, v in enumerate(r2["signals"]["w"]) if v is None] == [123]
    assert r2["capture"]["lost_samples"] == 1 and None not in r2["signals"]["u"]
    # the command line: every test reported, the refused one with its reason, exit 1
    assert main(["analyze", "--can-log", str(path), "--dbc", "gateway/ema.dbc", "--json"]) == 1
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line["node_id"] for line in lines] == [0, 1, 2]
    assert lines[0]["accepted"] is True, lines[0]["reasons"]
    assert lines[1]["accepted"] is False and lines[1]["reasons"] == [found[1].failure]


def test_offline_a_malformed_identity_gives_the_true_reason(
    rig_factory: Callable[..., Rig], tmp_path: Path
) -> None:
    frames = _bus_log(rig_factory)
    ident = PROTO.frame_id("Identity", 0)
    frames = [
        can.Message(arbitration_id=ident, data=bytes(m.data[:3]), is_extended_id=False, timestamp=m.timestamp)
        if m.arbitration_id == ident
        else m
        for m in frames
    ]
    found = {t.node_id: t for t in canlog.tests_from_log(write_can_log(tmp_path / "bus.asc", frames))}
    assert found[0].failure == (
        "Identity frame of node 0 malformed: DLC 3, expected 8 (Identity_N00, 0x680): "
        "the actuator and its constants are unknown"
    )
    assert found[1].record is not None and found[2].record is not None


def test_offline_the_live_time_outs_apply_on_the_logs_clock(
    rig_factory: Callable[..., Rig], tmp_path: Path
) -> None:
    frames = _bus_log(rig_factory)
    cut = frames[_data_index(frames, 0)[300]].timestamp
    late = [
        can.Message(
            arbitration_id=m.arbitration_id,
            data=bytes(m.data),
            is_extended_id=False,
            timestamp=m.timestamp + (0.3 if m.timestamp >= cut else 0.0),
        )
        for m in frames
    ]
    found = {t.node_id: t for t in canlog.tests_from_log(write_can_log(tmp_path / "late.blf", late))}
    assert found[0].failure is not None
    # the logger stamps in 2 ms steps: the gap opens after sample 298 or 299
    assert found[0].failure.startswith("the node went silent mid-test (nothing for 0.30 s after sample 29")
    # the three tests ran at once (max_parallel 4): the others saw the same silence
    for n in (1, 2):
        assert str(found[n].failure).startswith("the node went silent mid-test (nothing for 0.30 s"), n
    assert [t.failure for t in canlog.tests_from_log(write_can_log(tmp_path / "ok.blf", frames))] == [
        None
    ] * 3

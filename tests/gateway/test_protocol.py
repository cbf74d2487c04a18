"""The CAN protocol (gateway/ema.dbc, gateway.can.protocol): layout, round trips, resolution.

Oracles: the DBC's own declared ranges and steps (every encodable value comes back within half a
step, every bit pattern decodes and re-encodes to itself), the reference actuator (docs/model.md)
(its sensor noise and signal extremes), and a DBC deliberately broken in one node copy.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import can
import cantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from actuator.identification.perturbation import run_test
from actuator.model.params import REFERENCE, REFERENCE_LIMITS
from actuator.model.simulate import SensorNoise
from gateway.can import protocol as wire
from gateway.can.protocol import DBC_PATH, PAYLOADS, FrameError, Protocol, ProtocolError

PROTO = Protocol.load()
NODE_KINDS = [c for c in PAYLOADS if c.KIND not in wire.BROADCAST_KINDS]


def _signal(kind: str, field: str) -> cantools.database.can.Signal:
    return PROTO.message(kind).get_signal_by_name("".join(p.capitalize() for p in field.split("_")))


def test_the_dbc_defines_every_message_for_16_nodes_with_the_node_id_in_the_low_nibble() -> None:
    db = cantools.database.load_file(DBC_PATH)
    assert len(db.messages) == len(NODE_KINDS) * 16 + 1 == 10 * 16 + 1
    for cls in NODE_KINDS:
        base = PROTO.frame_id(cls.KIND, 0)
        assert base & 0xF == 0, cls.KIND
        for node in range(16):
            msg = PROTO.message(cls.KIND, node)
            assert msg.frame_id == base + node and msg.name == f"{cls.KIND}_N{node:02d}"
            assert msg.length == 8 and not msg.is_extended_frame
    ids = [m.frame_id for m in db.messages]
    assert len(set(ids)) == len(ids) and max(ids) <= 0x7FF


def test_a_node_copy_that_differs_from_node_0_is_refused(tmp_path: Path) -> None:
    text = DBC_PATH.read_text()
    broken = text.replace(
        "BO_ 645 TestData_N05: 8 Node05\n SG_ Sequence : 0|8@1+",
        "BO_ 645 TestData_N05: 8 Node05\n SG_ Sequence : 0|7@1+",
    )
    assert broken != text
    path = tmp_path / "broken.dbc"
    path.write_text(broken)
    with pytest.raises(ProtocolError, match="TestData_N05 differs from TestData_N00"):
        Protocol.load(path)
    garbled = tmp_path / "garbled.dbc"
    garbled.write_text(text.replace("BO_ 645 TestData_N05: 8", "BO_ 645 TestData_N05 8"))
    with pytest.raises(ProtocolError, match="is not a usable DBC file") as info:
        Protocol.load(garbled)
    assert "\n" not in str(info.value)
    missing = tmp_path / "missing.dbc"
    without = re.sub(r"BO_ 1807 Heartbeat_N15:.*?\n\n", "", text, flags=re.S)
    missing.write_text("\n".join(line for line in without.splitlines() if " 1807 " not in line))
    with pytest.raises(ProtocolError, match="no message Heartbeat_N15"):
        Protocol.load(missing)


def test_a_file_that_is_not_a_dbc_is_refused_in_a_short_line(tmp_path: Path) -> None:
    # cantools quotes the offending line: a one-line JSON record given as --dbc filled the
    # terminal with the whole file
    path = tmp_path / "record.json"
    path.write_text('{"schema": "ema.test/1", "signals": {"u": [' + ", ".join(["0.5"] * 5000) + "]}}")
    with pytest.raises(ProtocolError, match="is not a usable DBC file") as info:
        Protocol.load(path)
    message = str(info.value)
    assert "\n" not in message and len(message) < 300 + len(str(path.resolve())), len(message)
    assert str(path.resolve()) in message


def _payloads(cls: type) -> st.SearchStrategy[object]:
    """Instances with every field drawn across its signal's declared range."""
    fields = {}
    for f in dataclasses.fields(cls):
        sig = _signal(cls.KIND, f.name)
        lo, hi = float(sig.minimum), float(sig.maximum)
        if f.type == "int":
            fields[f.name] = st.integers(int(lo), int(hi))
        else:
            fields[f.name] = st.floats(lo, hi, allow_nan=False)
    return st.builds(cls, **fields)


@pytest.mark.parametrize("cls", PAYLOADS, ids=lambda c: c.KIND)
@settings(max_examples=150, deadline=None)
@given(data=st.data(), node=st.integers(0, 15))
def test_encode_decode_round_trip_within_half_a_step(cls: type, data: st.DataObject, node: int) -> None:
    payload = data.draw(_payloads(cls))
    target = None if cls.KIND in wire.BROADCAST_KINDS else node
    frame = PROTO.encode(payload, target, timestamp=12.5)  # type: ignore[arg-type]
    assert frame.dlc == 8 and not frame.is_extended_id
    back = PROTO.decode(frame)
    assert back is not None and back.node == target and back.timestamp == 12.5
    assert type(back.payload) is cls
    for f in dataclasses.fields(cls):
        want, got = getattr(payload, f.name), getattr(back.payload, f.name)
        step = float(_signal(cls.KIND, f.name).scale)
        if f.type == "int":
            assert got == want, f.name
        else:
            assert abs(got - want) <= step / 2 * (1 + 1e-9) + 1e-12, (f.name, want, got, step)
    # decoded values sit exactly on the grid: a second round trip changes nothing
    assert PROTO.decode(PROTO.encode(back.payload, target)).payload == back.payload  # type: ignore[arg-type,union-attr]


def _used_bits(msg: cantools.database.can.Message) -> int:
    mask = 0
    for s in msg.signals:
        mask |= ((1 << s.length) - 1) << s.start
    return mask


@pytest.mark.parametrize("cls", PAYLOADS, ids=lambda c: c.KIND)
@settings(max_examples=100, deadline=None)
@given(raw=st.binary(min_size=8, max_size=8))
def test_every_bit_pattern_decodes_and_encodes_back_to_itself(cls: type, raw: bytes) -> None:
    node = None if cls.KIND in wire.BROADCAST_KINDS else 7
    msg = PROTO.message(cls.KIND, node)
    mask = _used_bits(msg)
    frame = can.Message(arbitration_id=msg.frame_id, data=raw, is_extended_id=False)
    decoded = PROTO.decode(frame)
    assert decoded is not None
    # unchecked: a raw 0 decodes below a range that starts one step above it (out_of_range says so)
    again = PROTO.encode(decoded.payload, node, check=False)
    value = int.from_bytes(raw, "little")
    assert int.from_bytes(again.data, "little") == value & mask  # unused bits are sent as 0
    for f in dataclasses.fields(cls):
        sig = _signal(cls.KIND, f.name)
        v = getattr(decoded.payload, f.name)
        inside = float(sig.minimum) - sig.scale / 2 <= v <= float(sig.maximum) + sig.scale / 2
        assert inside == (not any(p.startswith(f"{sig.name} ") for p in PROTO.out_of_range(decoded.payload)))


def test_the_signals_leave_no_bit_unused_where_the_samples_travel() -> None:
    for kind in ("TestData", "TestCommand", "Feedback", "Identity", "Constants"):
        assert _used_bits(PROTO.message(kind)) == (1 << 64) - 1, kind


def test_values_out_of_range_and_short_frames_are_frame_errors() -> None:
    with pytest.raises(FrameError, match="TestData_N02"):
        PROTO.encode(wire.TestData(0, 0.0, 25.0, 0.0, 0.0), 2)  # 25 A > 20.475 A
    short = can.Message(arbitration_id=PROTO.frame_id("TestData", 2), data=b"\x00" * 4, is_extended_id=False)
    with pytest.raises(
        FrameError, match=r"^TestData frame of node 2 malformed: DLC 4, expected 8 \(TestData_N02, 0x282\)$"
    ) as info:
        PROTO.decode(short)
    assert (info.value.kind, info.value.node) == ("TestData", 2)
    foreign = can.Message(arbitration_id=0x7E8, data=b"\x00" * 8, is_extended_id=False)
    assert PROTO.decode(foreign) is None
    assert PROTO.decode(can.Message(arbitration_id=0x282, is_error_frame=True)) is None


RESOLUTION = re.compile(r"resolution ([0-9.]+) (mA|A|rad/s|mV|V|um|m)\b")
UNIT = {"mA": 1e-3, "A": 1.0, "rad/s": 1.0, "mV": 1e-3, "V": 1.0, "um": 1e-6, "m": 1.0}


@pytest.mark.parametrize(
    ("kind", "field", "noise"),
    [
        ("TestData", "current", SensorNoise().i),
        ("TestData", "speed", SensorNoise().w),
        ("TestData", "position", SensorNoise().x),
        ("Feedback", "current", SensorNoise().i),
        ("Feedback", "speed", SensorNoise().w),
        ("Feedback", "position", SensorNoise().x),
    ],
)
def test_measurements_are_resolved_better_than_the_reference_sensor_noise(
    kind: str, field: str, noise: float
) -> None:
    sig = _signal(kind, field)
    step = float(sig.scale)
    assert step <= noise / 2, "one step is at most half the noise std"
    # rounding adds step^2/12 to the noise variance: at most 2 % here
    assert step**2 / 12 <= 0.021 * noise**2
    comment = sig.comment if isinstance(sig.comment, str) else (sig.comments or {}).get(None, "")
    m = RESOLUTION.search(comment or "")
    assert m is not None, f"the DBC comment of {kind}.{field} states its resolution"
    assert math.isclose(float(m.group(1)) * UNIT[m.group(2)], step, rel_tol=1e-9), comment


def test_the_ranges_hold_the_reference_actuator() -> None:
    lim = REFERENCE_LIMITS
    p = REFERENCE
    no_load_speed = p.Kt * lim.supply_v / (p.R * p.D + p.Kt * p.Ke)  # steady state at full supply
    lo, hi = PROTO.limits("TestData", "speed")
    assert no_load_speed < hi and -no_load_speed > lo
    assert PROTO.limits("TestData", "current")[1] > lim.current_limit_a
    assert PROTO.limits("TestData", "voltage")[1] > lim.supply_v
    traj = run_test(REFERENCE, seed=1)  # the default 4 s test: travel from its start
    travel = float(np.max(np.abs(traj.x_true - traj.x_true[0])))
    assert travel < PROTO.limits("TestData", "position")[1] / 2
    # the applied input is sent in steps of 12.5 mV; the node rounds its excitation to them
    assert PROTO.resolution("TestData", "voltage") == 0.0125


def test_the_protocol_tables_of_the_docs_are_generated_from_the_dbc() -> None:
    from gateway.can.dbc_doc import protocol_tables, replace_tables

    doc = (DBC_PATH.parents[1] / "docs" / "gateway.md").read_text(encoding="utf-8")
    tables = protocol_tables(PROTO)
    assert replace_tables(doc, tables) == doc, "run: python -m gateway.can.dbc_doc --write docs/gateway.md"
    for cls in PAYLOADS:
        assert f"**{cls.KIND}**" in doc
        for f in dataclasses.fields(cls):
            assert f"| {''.join(p.capitalize() for p in f.name.split('_'))} |" in tables


def test_the_dbc_ranges_of_the_identity_agree_with_the_record_rules() -> None:
    """A value the record refuses (not above 0) is outside the DBC's range, and vice versa: a raw 0
    in AmplifierGain, GearRatio, ScrewLead, SupplyVoltage or CurrentLimit is out of range."""
    from contract.record import RecordConstants, RecordLimits

    db = cantools.database.load_file(DBC_PATH, strict=True)
    signals = {
        (RecordConstants, "amplifier_gain"): ("Constants", "AmplifierGain"),
        (RecordConstants, "gear_ratio"): ("Constants", "GearRatio"),
        (RecordConstants, "screw_lead_m"): ("Constants", "ScrewLead"),
        (RecordLimits, "supply_v"): ("Identity", "SupplyVoltage"),
        (RecordLimits, "current_limit_a"): ("Identity", "CurrentLimit"),
    }
    for (model, name), (kind, sig_name) in signals.items():
        # the record's bound as its published JSON schema states it (exclusiveMinimum)
        prop = model.model_json_schema()["properties"][name]
        (gt,) = [b["exclusiveMinimum"] for b in [prop, *prop.get("anyOf", [])] if "exclusiveMinimum" in b]
        for node in range(16):
            sig = db.get_message_by_name(f"{kind}_N{node:02d}").get_signal_by_name(sig_name)
            assert sig.minimum > gt, (sig_name, node)  # the record's rule holds over the whole range
            assert sig.offset <= gt, "a raw 0 is at or below the record's bound"
            assert math.isclose(sig.minimum, sig.offset + sig.scale), "the range starts one step above 0"
        payload_cls = wire.Constants if kind == "Constants" else wire.Identity
        raw0 = PROTO.decode(
            can.Message(arbitration_id=PROTO.frame_id(kind, 5), data=bytes(8), is_extended_id=False)
        )
        assert raw0 is not None and isinstance(raw0.payload, payload_cls)
        assert any(p.startswith(f"{sig_name} 0 ") for p in PROTO.out_of_range(raw0.payload)), sig_name
    ctrl = db.get_message_by_name("Identity_N00").get_signal_by_name("ControlRate")
    assert ctrl.minimum > 0  # the live loop divides by it
    for name in ("KnownKe",):
        assert db.get_message_by_name("Constants_N00").get_signal_by_name(name).minimum == 0  # 0: not known
    known = db.get_message_by_name("KnownParameters_N00")
    assert [(s.name, s.minimum) for s in known.signals] == [("KnownKt", 0), ("KnownJ", 0)]


def test_known_kt_and_j_travel_with_their_resolution() -> None:
    frame = PROTO.encode(wire.KnownParameters(known_kt=0.0513, known_j=1.02e-4), 9)
    assert frame.arbitration_id == 0x649
    back = PROTO.decode(frame)
    assert back is not None and isinstance(back.payload, wire.KnownParameters)
    assert back.payload.known_kt == pytest.approx(0.0513, abs=5e-6)
    assert back.payload.known_j == pytest.approx(1.02e-4, abs=5e-11)
    assert wire.PROTOCOL_VERSION in wire.SUPPORTED_PROTOCOL_VERSIONS == (1, 2)

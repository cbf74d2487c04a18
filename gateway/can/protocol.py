"""The EMA CAN protocol: typed frames encoded and decoded with cantools from ``gateway/ema.dbc``.

The DBC file is the single definition of the protocol (read it with any CAN tool). Each node
message exists in 16 identical copies, ``<Kind>_N<nn>`` with frame id ``base + nn``; `Protocol`
checks that when it loads the file, so a hand edit that breaks one copy fails loudly.

Every message has a frozen dataclass (`gateway.can.frames`, re-exported here) whose snake_case
fields are the message's CamelCase signals (``start_position`` <-> ``StartPosition``), in SI
units as the DBC scales them.

Examples
--------
>>> proto = Protocol.load()
>>> msg = proto.encode(TestData(sequence=7, voltage=2.0, current=1.25, speed=40.5, position=1e-3), node=3)
>>> hex(msg.arbitration_id)
'0x283'
>>> proto.decode(msg).payload.speed
40.5
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage
from numpy.typing import ArrayLike, NDArray

from gateway.can.frames import (
    BROADCAST_KINDS,
    CLIPPED_I,
    CLIPPED_U,
    CLIPPED_W,
    CLIPPED_X,
    FAULT_CURRENT_SENSOR,
    FAULT_DEMAND_TIMEOUT,
    FAULT_INTERNAL,
    FAULT_OVERCURRENT,
    FAULT_OVERTEMPERATURE,
    FAULT_POSITION_SENSOR,
    FAULT_SPEED_SENSOR,
    FAULT_SUPPLY,
    MAX_NODES,
    PAYLOADS,
    PROTOCOL_VERSION,
    SUPPORTED_PROTOCOL_VERSIONS,
    Command,
    Constants,
    ControlDemand,
    Decoded,
    DemandMode,
    Feedback,
    FrameError,
    GatewayHeartbeat,
    Heartbeat,
    Identity,
    KnownParameters,
    NodeMode,
    Payload,
    ProtocolError,
    Temperature,
    TemperatureSensor,
    TestCommand,
    TestData,
    TestEnd,
    TestResult,
    TestSignal,
    actuator_id,
)

__all__ = [
    "BROADCAST_KINDS",
    "CLIPPED_I",
    "CLIPPED_U",
    "CLIPPED_W",
    "CLIPPED_X",
    "DBC_PATH",
    "FAULT_CURRENT_SENSOR",
    "FAULT_DEMAND_TIMEOUT",
    "FAULT_INTERNAL",
    "FAULT_OVERCURRENT",
    "FAULT_OVERTEMPERATURE",
    "FAULT_POSITION_SENSOR",
    "FAULT_SPEED_SENSOR",
    "FAULT_SUPPLY",
    "MAX_NODES",
    "PAYLOADS",
    "PROTOCOL_VERSION",
    "SUPPORTED_PROTOCOL_VERSIONS",
    "Command",
    "Constants",
    "ControlDemand",
    "Decoded",
    "DemandMode",
    "Feedback",
    "FrameError",
    "GatewayHeartbeat",
    "Heartbeat",
    "Identity",
    "KnownParameters",
    "NodeMode",
    "Payload",
    "Protocol",
    "ProtocolError",
    "Temperature",
    "TemperatureSensor",
    "TestCommand",
    "TestData",
    "TestEnd",
    "TestResult",
    "TestSignal",
    "actuator_id",
]

DBC_PATH = Path(__file__).resolve().parents[1] / "ema.dbc"  # gateway/ema.dbc, where the docs point


def _signal_name(field: str) -> str:
    return "".join(part.capitalize() for part in field.split("_"))


@dataclass(frozen=True)
class _Codec:
    """How one payload class maps onto one DBC message layout."""

    cls: type[Any]
    fields: tuple[tuple[str, str, bool], ...]  # (field, signal, is_int)


class Protocol:
    """The protocol as read from a DBC file: encode payloads to frames and decode frames back.

    Parameters
    ----------
    db : cantools Database
        The loaded DBC; checked against the payload classes of this module.

    Raises
    ------
    ProtocolError
        If a message or signal is missing, a node copy differs from node 0, or an id is off.
    """

    def __init__(self, db: Database) -> None:
        self.db = db
        self._codecs: dict[str, _Codec] = {}
        self._by_id: dict[int, tuple[DbcMessage, _Codec, int | None]] = {}
        self._messages: dict[tuple[str, int | None], DbcMessage] = {}
        for cls in PAYLOADS:
            self._add(cls)

    @classmethod
    def load(cls, path: Path | str = DBC_PATH) -> Protocol:
        """Read a DBC file (default: the package's ``ema.dbc``); cached per path."""
        return _load(str(Path(path).resolve()))

    # --- set-up -------------------------------------------------------------------------------

    def _add(self, cls: type[Any]) -> None:
        kind: str = cls.KIND
        nodes: list[int | None] = [None] if kind in BROADCAST_KINDS else list(range(MAX_NODES))
        template: DbcMessage | None = None
        for node in nodes:
            name = kind if node is None else f"{kind}_N{node:02d}"
            try:
                msg = self.db.get_message_by_name(name)
            except KeyError:
                raise ProtocolError(f"the DBC has no message {name}") from None
            if template is None:
                template = msg
                codec = self._codec(cls, msg)
                self._codecs[kind] = codec
            elif msg.frame_id != template.frame_id + (node or 0) or _layout(msg) != _layout(template):
                raise ProtocolError(f"{name} differs from {template.name} (id or signal layout)")
            self._by_id[msg.frame_id] = (msg, codec, node)
            self._messages[(kind, node)] = msg

    @staticmethod
    def _codec(cls: type[Any], msg: DbcMessage) -> _Codec:
        signals = {s.name for s in msg.signals}
        fields = []
        for f in dataclasses.fields(cls):
            sig = _signal_name(f.name)
            if sig not in signals:
                raise ProtocolError(f"{msg.name} has no signal {sig} (field {cls.__name__}.{f.name})")
            fields.append((f.name, sig, f.type in ("int", int)))
        extra = signals - {s for _, s, _ in fields}
        if extra:
            raise ProtocolError(f"{msg.name} has signals this code does not know: {sorted(extra)}")
        return _Codec(cls, tuple(fields))

    # --- queries ------------------------------------------------------------------------------

    def message(self, kind: str, node: int | None = 0) -> DbcMessage:
        """The DBC message of a kind (``"TestData"``) for a node (None for a broadcast)."""
        return self._messages[(kind, None if kind in BROADCAST_KINDS else node)]

    def frame_id(self, kind: str, node: int | None = 0) -> int:
        """The arbitration id of a kind for a node."""
        return int(self.message(kind, node).frame_id)

    def resolution(self, kind: str, field: str) -> float:
        """One least-significant bit of a field [its unit]."""
        return float(self.message(kind).get_signal_by_name(_signal_name(field)).scale)

    def on_grid(self, kind: str, field: str, values: ArrayLike) -> NDArray[np.float64]:
        """Values rounded to a field's step and written without float noise (``3.3375``, not
        ``3.3375000000000004``): what a frame carries, as exact decimals."""
        lsb = self.resolution(kind, field)
        decimals = max(0, -math.floor(math.log10(lsb))) + 2
        out: NDArray[np.float64] = np.round(lsb * np.round(np.asarray(values, dtype=float) / lsb), decimals)
        return out

    def limits(self, kind: str, field: str) -> tuple[float, float]:
        """The encodable range ``(minimum, maximum)`` of a field [its unit]."""
        sig = self.message(kind).get_signal_by_name(_signal_name(field))
        assert sig.minimum is not None and sig.maximum is not None
        return float(sig.minimum), float(sig.maximum)

    def out_of_range(self, payload: Payload) -> list[str]:
        """The fields of a decoded payload outside their DBC range, one phrase each.

        Decoding does not check ranges (every bit pattern decodes): a sender can put a raw 0 in
        a signal whose range starts one step above it. A receiver that relies on a value asks
        here, e.g. ``["GearRatio 0 (the DBC allows 0.01 to 655.35)"]``.
        """
        msg = self.message(payload.KIND, 0)
        problems = []
        for name, sig_name, _ in self._codecs[payload.KIND].fields:
            sig = msg.get_signal_by_name(sig_name)
            value = getattr(payload, name)
            lo, hi = sig.minimum, sig.maximum
            # half a step of slack: a decoded value is on the grid, the range's ends may not be
            slack = abs(float(sig.scale)) / 2
            if (lo is not None and value < lo - slack) or (hi is not None and value > hi + slack):
                problems.append(f"{sig_name} {value:g} (the DBC allows {_g(lo)} to {_g(hi)})")
        return problems

    # --- encode / decode ----------------------------------------------------------------------

    def encode(
        self, payload: Payload, node: int | None = None, timestamp: float = 0.0, *, check: bool = True
    ) -> can.Message:
        """A CAN frame carrying ``payload`` for ``node`` (None only for broadcast kinds).

        ``check=False`` skips cantools' range checks (a third of the cost of an encode): only for
        the 1 kHz control frames, whose senders clip every value into its signal's range first.

        Raises
        ------
        FrameError
            If a value lies outside its signal's range (with ``check``).
        """
        kind = payload.KIND
        msg = self.message(kind, node)
        codec = self._codecs[kind]
        values = {sig: getattr(payload, name) for name, sig, _ in codec.fields}
        try:
            data = msg.encode(values, strict=check)
        except (cantools.database.EncodeError, ValueError) as exc:
            raise FrameError(f"cannot encode {msg.name}: {exc}") from None
        return can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False, timestamp=timestamp)

    def decode(self, frame: can.Message) -> Decoded | None:
        """The payload of a frame, or None for a frame that is not part of this protocol.

        Raises
        ------
        FrameError
            If the frame has a protocol id but cannot be decoded: its length (DLC) is not the
            message's, e.g. ``"Identity frame of node 3 malformed: DLC 3, expected 8 (...)"``.
        """
        if frame.is_extended_id or frame.is_error_frame or frame.is_remote_frame:
            return None
        entry = self._by_id.get(frame.arbitration_id)
        if entry is None:
            return None
        msg, codec, node = entry
        kind = codec.cls.KIND
        data = bytes(frame.data)
        if len(data) != msg.length:
            who = "broadcast" if node is None else f"of node {node}"
            raise FrameError(
                f"{kind} frame {who} malformed: DLC {len(data)}, expected {msg.length} "
                f"({msg.name}, 0x{msg.frame_id:03x})",
                kind,
                node,
            )
        try:
            values = msg.decode(data, decode_choices=False, allow_truncated=False)
        except (cantools.database.DecodeError, ValueError) as exc:
            raise FrameError(f"cannot decode {msg.name} (0x{msg.frame_id:03x}): {exc}", kind, node) from None
        assert isinstance(values, Mapping)
        kwargs = {name: _number(values[sig], is_int) for name, sig, is_int in codec.fields}
        return Decoded(node, codec.cls(**kwargs), float(frame.timestamp))


def _g(x: float | None) -> str:
    return "-inf" if x is None else f"{x:.10g}"


def _number(value: object, is_int: bool) -> int | float:
    # decode_choices=False: every value is a plain number
    assert isinstance(value, int | float)
    return int(value) if is_int else float(value)


def _layout(msg: DbcMessage) -> list[tuple[Any, ...]]:
    return [
        (s.name, s.start, s.length, s.byte_order, s.is_signed, s.scale, s.offset, s.minimum, s.maximum)
        for s in msg.signals
    ]


@cache
def _load(path: str) -> Protocol:
    try:
        db = cantools.database.load_file(path, database_format="dbc", strict=True)
    except OSError as exc:
        raise ProtocolError(f"cannot read the DBC file {path}: {exc.strerror or exc}") from None
    except Exception as exc:  # cantools raises its own parse errors; say which file
        why = " ".join(str(exc).split())
        if len(why) > 200:  # cantools quotes the offending line, which may be the whole file
            why = why[:200] + " ..."
        raise ProtocolError(f"{path} is not a usable DBC file: {why}") from None
    if not isinstance(db, Database):
        raise ProtocolError(f"{path} is not a CAN database")
    return Protocol(db)

"""The EMA CAN protocol's vocabulary: the frames as typed payloads, their enums and bit flags.

Every message of ``gateway/ema.dbc`` has a frozen dataclass here whose snake_case fields are the
message's CamelCase signals (``start_position`` <-> ``StartPosition``), in SI units as the DBC
scales them; `gateway.can.protocol.Protocol` encodes and decodes them. Import them from
``gateway.can.protocol`` (which re-exports this module) or from here.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any, ClassVar, TypeAlias

__all__ = [
    "BROADCAST_KINDS",
    "CLIPPED_I",
    "CLIPPED_U",
    "CLIPPED_W",
    "CLIPPED_X",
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

MAX_NODES = 16
PROTOCOL_VERSION = 2
"""The version this code's nodes speak. Version 2 adds the KnownParameters frame to version 1."""
SUPPORTED_PROTOCOL_VERSIONS = (1, 2)
"""Versions the gateway reads: a version-1 node sends no KnownParameters (Kt and J unknown)."""


class ProtocolError(ValueError):
    """The DBC file does not define the protocol this code speaks; the message says where."""


class FrameError(ValueError):
    """A frame that cannot be decoded (wrong length) or encoded (a value out of range).

    Attributes
    ----------
    kind : str or None
        The message kind (``"Identity"``), when the frame's id is one of the protocol's.
    node : int or None
        The node it concerns (None for a broadcast or an unknown id).
    """

    def __init__(self, message: str, kind: str | None = None, node: int | None = None) -> None:
        super().__init__(message)
        self.kind = kind
        self.node = node


class NodeMode(enum.IntEnum):
    """``Heartbeat.Mode``: what the node is doing."""

    OFF = 0
    VOLTAGE = 1
    CURRENT = 2
    TESTING = 3
    FAULT = 4


class DemandMode(enum.IntEnum):
    """``ControlDemand.Mode``: what the gateway asks for."""

    OFF = 0
    VOLTAGE = 1
    CURRENT = 2


class Command(enum.IntEnum):
    """``TestCommand.Command``."""

    NONE = 0
    START = 1
    ABORT = 2


class TestSignal(enum.IntEnum):
    """``TestCommand.Signal``: the excitation."""

    __test__ = False
    NOISE = 0
    PRBS = 1


class TemperatureSensor(enum.IntEnum):
    """Temperature.Sensor: where the temperature is measured (NONE: no sensor, no temperature)."""

    NONE = 0
    WINDING = 1
    HOUSING = 2


class TestResult(enum.IntEnum):
    """``TestEnd.Result``: how a test ended."""

    __test__ = False
    COMPLETE = 0
    ABORTED = 1
    DRIVE_FAULT = 2
    BUSY = 3
    BAD_PARAMETERS = 4


# Heartbeat.FaultBits
FAULT_OVERCURRENT = 1 << 0
FAULT_SUPPLY = 1 << 1
FAULT_CURRENT_SENSOR = 1 << 2
FAULT_SPEED_SENSOR = 1 << 3
FAULT_POSITION_SENSOR = 1 << 4
FAULT_DEMAND_TIMEOUT = 1 << 5
FAULT_OVERTEMPERATURE = 1 << 6
FAULT_INTERNAL = 1 << 7

# TestEnd.Clipped
CLIPPED_U, CLIPPED_I, CLIPPED_W, CLIPPED_X = 1, 2, 4, 8


@dataclass(frozen=True)
class GatewayHeartbeat:
    """Gateway to all nodes, 10 Hz; ``identify_request=1`` asks every node for Identity and Constants."""

    KIND: ClassVar[str] = "GatewayHeartbeat"
    counter: int
    identify_request: int = 0


@dataclass(frozen=True)
class Heartbeat:
    """Node status, 10 Hz: `NodeMode`, ``at_rest`` (0/1), fault bits, counters, uptime [s]."""

    KIND: ClassVar[str] = "Heartbeat"
    mode: int
    at_rest: int
    fault_bits: int
    counter: int
    tests_run: int
    uptime: int


@dataclass(frozen=True)
class Identity:
    """Serial number, protocol version, supply [V], current limit [A], control rate [Hz]."""

    KIND: ClassVar[str] = "Identity"
    serial_number: int
    protocol_version: int
    supply_voltage: float
    current_limit: float
    control_rate: float


@dataclass(frozen=True)
class Constants:
    """Ag [V/V], N [-], screw lead [m] and a known Ke [V s/rad] (0: not known)."""

    KIND: ClassVar[str] = "Constants"
    amplifier_gain: float
    gear_ratio: float
    screw_lead: float
    known_ke: float = 0.0


@dataclass(frozen=True)
class KnownParameters:
    """Protocol version 2: a known Kt [N m/A] and J [kg m^2] (0: not known), sent with Constants."""

    KIND: ClassVar[str] = "KnownParameters"
    known_kt: float = 0.0
    known_j: float = 0.0


@dataclass(frozen=True)
class ControlDemand:
    """Gateway to node at the control rate: `DemandMode`, counter, voltage [V] or current [A]."""

    KIND: ClassVar[str] = "ControlDemand"
    mode: int
    counter: int
    voltage_demand: float = 0.0
    current_demand: float = 0.0


@dataclass(frozen=True)
class Feedback:
    """Node to gateway at the control rate: current [A], speed [rad/s], position [m]."""

    KIND: ClassVar[str] = "Feedback"
    counter: int
    current: float
    speed: float
    position: float


@dataclass(frozen=True)
class TestCommand:
    """Start (or abort) a perturbation test: seed, duration [s], rate [Hz], RMS [V], bandwidth [Hz],
    offset [V]."""

    __test__ = False
    KIND: ClassVar[str] = "TestCommand"
    command: int
    signal: int = 0
    seed: int = 0
    duration: float = 0.0
    sample_rate: float = 0.0
    amplitude: float = 0.0
    bandwidth: float = 0.0
    offset: float = 0.0


@dataclass(frozen=True)
class TestData:
    """One test sample: sequence (mod 256), u [V], i [A], w [rad/s], x - x0 [m]."""

    __test__ = False
    KIND: ClassVar[str] = "TestData"
    sequence: int
    voltage: float
    current: float
    speed: float
    position: float


@dataclass(frozen=True)
class TestEnd:
    """End of a test: `TestResult`, clipped-signal bits, samples sent, seed, start position [m]."""

    __test__ = False
    KIND: ClassVar[str] = "TestEnd"
    result: int
    clipped: int
    samples: int
    seed: int
    start_position: float


@dataclass(frozen=True)
class Temperature:
    """Node to gateway, 1 Hz and at each test's start: winding temperature [C], `TemperatureSensor`."""

    KIND: ClassVar[str] = "Temperature"
    winding: float
    sensor: int = 1


Payload: TypeAlias = (
    GatewayHeartbeat
    | Heartbeat
    | Identity
    | Constants
    | KnownParameters
    | ControlDemand
    | Feedback
    | TestCommand
    | TestData
    | TestEnd
    | Temperature
)
PAYLOADS: tuple[type[Any], ...] = (
    GatewayHeartbeat,
    Heartbeat,
    Identity,
    Constants,
    KnownParameters,
    ControlDemand,
    Feedback,
    TestCommand,
    TestData,
    TestEnd,
    Temperature,
)
BROADCAST_KINDS = frozenset({"GatewayHeartbeat"})


@dataclass(frozen=True)
class Decoded:
    """A decoded frame: the node it concerns (None for a broadcast), its payload, its timestamp [s]."""

    node: int | None
    payload: Payload
    timestamp: float


def actuator_id(serial_number: int) -> str:
    """The name the gateway gives the actuator with this serial number: ``EMA-<4 digits at least>``."""
    return f"EMA-{serial_number:04d}"

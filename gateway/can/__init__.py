"""The CAN side of the gateway: the EMA protocol, the bus, and a test from its plan to its record.

- ``frames``: the protocol's vocabulary: one frozen dataclass per message, the enums and bit flags;
- ``protocol``: those frames encoded and decoded with cantools from ``gateway/ema.dbc`` (the DBC
  stays at the top of ``gateway/``, where the docs and CAN tools point; `DBC_PATH`);
- ``bus``: the python-can bus from settings (`open_bus`);
- ``testplan``: what the gateway asks of a node for a test (`TestPlan`);
- ``identity``: who a node is, from its Identity, Constants and KnownParameters frames
  (`NodeIdentity`, refused when they break the record's rules);
- ``assembly``: a test's frames checked as they come and turned into an ``ema.test/1`` record
  (`TestAssembly`, `build_record`), lost frames and all;
- ``capture``: the same on a live bus, with time-outs (`Capture`);
- ``canlog``: raw CAN logs of tests (``.blf``, ``.asc``), written by the gateway and read back
  offline (``ema analyze --can-log``);
- ``dbc_doc``: the protocol tables of ``docs/gateway.md``, generated from the DBC.

Public names: ``__all__`` below, importable from ``gateway.can`` (``dbc_doc`` is a script's module
and is imported on its own).
"""

from gateway.can.assembly import MAX_LOST_FRACTION, MAX_LOST_RUN, Failure, TestAssembly, build_record
from gateway.can.bus import BusOpenError, open_bus
from gateway.can.canlog import LOG_FORMATS, LoggedTest, tests_from_log, write_can_log
from gateway.can.capture import Capture, Timeouts, check_timeouts
from gateway.can.identity import IDENTITY_KINDS, NodeIdentity, missing_parts
from gateway.can.protocol import (
    BROADCAST_KINDS,
    CLIPPED_I,
    CLIPPED_U,
    CLIPPED_W,
    CLIPPED_X,
    DBC_PATH,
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
    Protocol,
    ProtocolError,
    TestCommand,
    TestData,
    TestEnd,
    TestResult,
    TestSignal,
    actuator_id,
)
from gateway.can.testplan import TestPlan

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
    "IDENTITY_KINDS",
    "LOG_FORMATS",
    "MAX_LOST_FRACTION",
    "MAX_LOST_RUN",
    "MAX_NODES",
    "PAYLOADS",
    "PROTOCOL_VERSION",
    "SUPPORTED_PROTOCOL_VERSIONS",
    "BusOpenError",
    "Capture",
    "Command",
    "Constants",
    "ControlDemand",
    "Decoded",
    "DemandMode",
    "Failure",
    "Feedback",
    "FrameError",
    "GatewayHeartbeat",
    "Heartbeat",
    "Identity",
    "KnownParameters",
    "LoggedTest",
    "NodeIdentity",
    "NodeMode",
    "Payload",
    "Protocol",
    "ProtocolError",
    "TestAssembly",
    "TestCommand",
    "TestData",
    "TestEnd",
    "TestPlan",
    "TestResult",
    "TestSignal",
    "Timeouts",
    "actuator_id",
    "build_record",
    "check_timeouts",
    "missing_parts",
    "open_bus",
    "tests_from_log",
    "write_can_log",
]

"""Who a node is: its Identity, Constants and KnownParameters frames checked and joined.

`NodeIdentity.from_parts` turns a node's Identity, Constants and KnownParameters frames into the
actuator's identity and checks them: protocol version, every value within the DBC's range, the
record's own rules for constants and limits, the analysis's rules for known parameters. A node
that breaks them is *refused* (`NodeIdentity.refused` says why): it is not tested, and only its
tests are lost.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from pydantic import ValidationError

from actuator.identification.physics import Closure
from actuator.model.params import Constants as PhysicalConstants
from contract.record import RecordConstants, RecordLimits
from gateway.can import protocol as wire
from gateway.can.protocol import Protocol

__all__ = ["IDENTITY_KINDS", "NodeIdentity", "missing_parts"]
IDENTITY_KINDS = ("Identity", "Constants", "KnownParameters")
"""The frames that say who a node is, sent together when the gateway asks."""


@dataclass(frozen=True)
class NodeIdentity:
    """Who a node is, from its Identity, Constants and (protocol version 2) KnownParameters frames.

    ``refused`` is None for a node the gateway tests, otherwise why it does not.
    """

    node_id: int
    serial_number: int
    constants: PhysicalConstants
    supply_v: float
    current_limit_a: float
    control_rate_hz: float
    known_ke: float | None = None
    known_kt: float | None = None
    known_j: float | None = None
    protocol_version: int = 1
    refused: str | None = None

    @property
    def actuator_id(self) -> str:
        """``EMA-<serial, 4 digits at least>``."""
        return wire.actuator_id(self.serial_number)

    @property
    def known(self) -> dict[str, float]:
        """The record's ``known`` block: the parameters the node knows (``{}`` when none)."""
        pairs = (("Ke", self.known_ke), ("Kt", self.known_kt), ("J", self.known_j))
        return {k: v for k, v in pairs if v is not None}

    @classmethod
    def from_frames(
        cls,
        node_id: int,
        ident: wire.Identity,
        const: wire.Constants,
        known: wire.KnownParameters | None = None,
        proto: Protocol | None = None,
    ) -> NodeIdentity:
        """From the decoded frames (values tidied to their protocol step), checked.

        Never raises on bad values: a node whose frames break the rules gets ``refused`` with
        the reason (see `NodeIdentity.refused`).
        """
        kt = known.known_kt if known is not None else 0.0
        j = known.known_j if known is not None else 0.0
        node = cls(
            node_id=node_id,
            serial_number=ident.serial_number,
            constants=PhysicalConstants(
                amplifier_gain=round(const.amplifier_gain, 6),
                gear_ratio=round(const.gear_ratio, 6),
                screw_lead_m=round(const.screw_lead, 9),
            ),
            supply_v=round(ident.supply_voltage, 6),
            current_limit_a=round(ident.current_limit, 6),
            control_rate_hz=round(ident.control_rate, 6),
            known_ke=round(const.known_ke, 8) if const.known_ke > 0 else None,
            known_kt=round(kt, 8) if kt > 0 else None,
            known_j=round(j, 12) if j > 0 else None,
            protocol_version=ident.protocol_version,
        )
        reason = _refusal(proto or Protocol.load(), node, [p for p in (ident, const, known) if p is not None])
        return node if reason is None else _with_refusal(node, reason)

    @classmethod
    def from_parts(
        cls, node_id: int, parts: Mapping[str, wire.Payload], proto: Protocol | None = None
    ) -> NodeIdentity | None:
        """From the newest identity frames of a node by kind (`IDENTITY_KINDS`); None until the
        node has sent all that its protocol version sends (`missing_parts`)."""
        if missing_parts(parts):
            return None
        ident, const, known = (parts.get(k) for k in IDENTITY_KINDS)
        assert isinstance(ident, wire.Identity) and isinstance(const, wire.Constants)
        if not isinstance(known, wire.KnownParameters) or ident.protocol_version < 2:
            known = None  # version 1 has no such frame: a stray one is not read
        return cls.from_frames(node_id, ident, const, known, proto)


def missing_parts(parts: Mapping[str, wire.Payload]) -> list[str]:
    """The identity frames still missing: Identity and Constants, and KnownParameters from a
    node whose Identity says protocol version 2 or later."""
    missing = [k for k in ("Identity", "Constants") if k not in parts]
    ident = parts.get("Identity")
    if isinstance(ident, wire.Identity) and ident.protocol_version >= 2 and "KnownParameters" not in parts:
        if ident.protocol_version in wire.SUPPORTED_PROTOCOL_VERSIONS:
            missing.append("KnownParameters")
    return missing


def _with_refusal(node: NodeIdentity, reason: str) -> NodeIdentity:
    return NodeIdentity(**{**node.__dict__, "refused": reason})


def _refusal(proto: Protocol, node: NodeIdentity, frames: list[wire.Payload]) -> str | None:
    """Why the gateway cannot test this node, or None."""
    n = node.node_id
    v = node.protocol_version
    if v not in wire.SUPPORTED_PROTOCOL_VERSIONS:
        versions = " and ".join(str(x) for x in wire.SUPPORTED_PROTOCOL_VERSIONS)
        return f"node {n} speaks protocol version {v}; this gateway reads versions {versions}"
    for frame in frames:
        bad = proto.out_of_range(frame)
        if bad:
            return f"the {frame.KIND} frame of node {n} is out of range: {'; '.join(bad)}"
    c = node.constants
    try:
        RecordConstants(amplifier_gain=c.amplifier_gain, gear_ratio=c.gear_ratio, screw_lead_m=c.screw_lead_m)
        RecordLimits(supply_v=node.supply_v, current_limit_a=node.current_limit_a)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        return f"node {n} reports constants a test record cannot hold: {where} {err['msg'].lower()}"
    try:
        Closure.from_known(node.known)
    except ValueError as exc:
        return f"the known parameters of node {n} cannot be used: {exc}"
    return None

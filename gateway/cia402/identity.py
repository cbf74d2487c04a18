"""Who a CiA 402 drive is and what it can be tested in, read by SDO.

The actuator is named from the identity object 0x1018 (``<prefix>-<serial>``, the prefix from
the vendor table); the constants come from the drive's factor objects where CiA 402 defines them
(gear ratio 0x6091, feed constant 0x6092, rated current 0x6075, rated torque 0x6076, max current
0x6073, DC link 0x6079), the rest from the per-actuator config file. The test mode is the best
the drive offers (`choose_mode`):

- the vendor's voltage mode (vendors.toml): the six-parameter test, noise on the voltage;
  the analysis gives R, L, D, J, Kt, Ke with std;
- cyclic synchronous torque (mode 10) only: noise on the torque (current) demand; the analysis
  gives J, D and the Coulomb friction with std, and refuses R, L and Ke with the reason;
- neither: not tested (refused with the reason).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from canopen import RemoteNode

from actuator.model.params import Constants
from gateway.cia402.drive_config import DriveConfig
from gateway.cia402.scaling import Scaling
from gateway.cia402.vendors import Vendor, match_vendor

__all__ = [
    "IDENTITY_OBJECTS",
    "DriveIdentity",
    "choose_mode",
    "identity_from_objects",
    "read_identity",
    "with_mode",
]

CST_BIT = 0x200  # 0x6502 bit 9: cyclic synchronous torque

IDENTITY_OBJECTS: tuple[tuple[int, int | None], ...] = (
    (0x1018, 1),
    (0x1018, 2),
    (0x1018, 3),
    (0x1018, 4),
    (0x6091, 1),
    (0x6091, 2),
    (0x6092, 1),
    (0x6092, 2),
    (0x6075, None),
    (0x6076, None),
    (0x6073, None),
)
"""Who the drive is and its factor objects: read at discovery, and again at the start of every
test, so that a log of the test holds them (`gateway.cia402.log_reader`)."""

Read = Callable[[int, int | None], int | None]
"""An object's value, or None when the drive has no such object."""


@dataclass(frozen=True)
class DriveIdentity:
    """One drive as the gateway knows it.

    ``refused`` is None for a drive the gateway tests, otherwise why it does not; ``mode`` is the
    test it gets: ``"voltage"`` or ``"cst"``.
    """

    node_id: int
    vendor_id: int
    product_code: int
    revision: int
    serial_number: int
    vendor: Vendor
    scaling: Scaling
    constants: Constants
    supply_v: float
    current_limit_a: float
    supported_modes: int
    heartbeat_ms: int
    known: dict[str, float] = field(default_factory=dict)
    mode: str | None = None
    refused: str | None = None

    @property
    def actuator_id(self) -> str:
        """``<prefix>-<serial, 4 digits at least>``."""
        return f"{self.vendor.prefix}-{self.serial_number:04d}"

    @property
    def name(self) -> str:
        """``EMA-0003 (node 3)``."""
        return f"{self.actuator_id} (node {self.node_id})"

    @property
    def offers_voltage(self) -> bool:
        """The vendor has a voltage mode, and (where the table names its bit) 0x6502 says so."""
        v = self.vendor
        if v.voltage_mode is None:
            return False
        return v.voltage_mode_bit is None or bool(self.supported_modes >> v.voltage_mode_bit & 1)

    @property
    def offers_cst(self) -> bool:
        """0x6502 bit 9, and the drive has a rated torque (the test's torque scale)."""
        return bool(self.supported_modes & CST_BIT) and self.scaling.rated_torque_mnm is not None


def read_identity(node: RemoteNode, vendors: list[Vendor], config: DriveConfig) -> DriveIdentity:
    """Read a drive's identity and constants by SDO and choose its test.

    Raises
    ------
    canopen.SdoCommunicationError, canopen.SdoAbortedError
        The drive does not answer, or refuses a read (the caller retries later).
    """
    sdo = node.sdo
    od = node.object_dictionary

    def read(index: int, sub: int | None = None) -> int | None:
        if index not in od or (sub is not None and sub not in od[index]):  # type: ignore[operator]
            return None
        v = sdo[index].raw if sub is None else sdo[index][sub].raw
        return int(v)

    ident = identity_from_objects(read, int(node.id or 0), vendors, config)
    supply_v = Scaling.dc_link_v(_must(read, 0x6079))
    ident = DriveIdentity(
        **{
            **ident.__dict__,
            "supply_v": supply_v,
            "supported_modes": _must(read, 0x6502),
            "heartbeat_ms": _must(read, 0x1017),
        }
    )
    if ident.refused:
        return ident
    if not supply_v > 0:
        return _refuse(ident, f"the DC link voltage (0x6079) reads {supply_v:g} V: the drive has no power")
    mode, why = choose_mode(ident, config.for_actuator(ident.actuator_id).mode)
    if mode is None:
        return _refuse(ident, why)
    return with_mode(ident, mode, config)


def identity_from_objects(
    read: Read, node_id: int, vendors: list[Vendor], config: DriveConfig
) -> DriveIdentity:
    """The drive's identity, scaling and constants from its `IDENTITY_OBJECTS` (``read`` gives
    each value), over the config file; no test mode yet (`with_mode`), refused when its factor
    objects cannot be used."""
    vendor_id, product, serial = _must(read, 0x1018, 1), _must(read, 0x1018, 2), _must(read, 0x1018, 4)
    revision = read(0x1018, 3) or 0
    vendor = match_vendor(vendors, vendor_id, product)
    scaling = Scaling(
        gear_motor_revs=_must(read, 0x6091, 1),
        gear_shaft_revs=_must(read, 0x6091, 2),
        feed=_must(read, 0x6092, 1),
        feed_shaft_revs=_must(read, 0x6092, 2),
        feed_unit_m=vendor.feed_unit_m,
        rated_current_ma=_must(read, 0x6075),
        rated_torque_mnm=read(0x6076, None),
        max_current_permille=_must(read, 0x6073),
        volts_per_unit=vendor.volts_per_unit,
    )
    aid = f"{vendor.prefix}-{serial:04d}"
    own = config.for_actuator(aid)
    problems = scaling.problems()
    gear = own.gear_ratio or (scaling.gear_ratio if not problems else 1.0)
    lead = own.screw_lead_m or (scaling.screw_lead_m if not problems else 1.0)
    ident = DriveIdentity(
        node_id=node_id,
        vendor_id=vendor_id,
        product_code=product,
        revision=revision,
        serial_number=serial,
        vendor=vendor,
        scaling=scaling,
        constants=Constants(own.amplifier_gain or 1.0, gear, lead),
        supply_v=0.0,
        current_limit_a=scaling.current_limit_a if not problems else 0.0,
        supported_modes=0,
        heartbeat_ms=0,
        known=dict(own.known),
    )
    if problems:
        return _refuse(ident, f"the drive's objects cannot be used: {problems[0]}")
    return ident


def with_mode(ident: DriveIdentity, mode: str, config: DriveConfig) -> DriveIdentity:
    """The identity with its test mode, and the known parameters that mode needs."""
    known = dict(config.for_actuator(ident.actuator_id).known)
    kt = ident.scaling.torque_constant
    if mode == "cst" and "Kt" not in known and "J" not in known and kt is not None:
        known["Kt"] = kt  # the current-driven test needs the torque scale: rated torque / current
    return DriveIdentity(**{**ident.__dict__, "mode": mode, "known": known})


def _must(read: Read, index: int, sub: int | None = None) -> int:
    v = read(index, sub)
    if v is None:
        where = f"0x{index:04X}" + (f" sub {sub}" if sub is not None else "")
        raise ValueError(f"the drive has no object {where}")
    return v


def choose_mode(ident: DriveIdentity, forced: str | None = None) -> tuple[str | None, str]:
    """The test that fits the drive: ``("voltage" | "cst", why)`` or ``(None, why not)``."""
    if forced == "voltage" and not ident.offers_voltage:
        return None, "the drive config asks for the voltage test, but the drive has no voltage mode"
    if forced == "cst" and not ident.offers_cst:
        return None, "the drive config asks for the CST test, but the drive has no cyclic synchronous torque"
    if forced:
        return forced, f"the drive config asks for the {forced} test"
    if ident.offers_voltage:
        return "voltage", "the drive applies a voltage demand (the vendor's mode)"
    if ident.offers_cst:
        return "cst", "the drive offers cyclic synchronous torque only: the mechanical test"
    return None, (
        f"the drive offers neither a voltage mode (none in the vendor table for {ident.vendor.name}) "
        f"nor cyclic synchronous torque (0x6502 = 0x{ident.supported_modes:08X})"
    )


def _refuse(ident: DriveIdentity, reason: str) -> DriveIdentity:
    return DriveIdentity(**{**ident.__dict__, "refused": reason})

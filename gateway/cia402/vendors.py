"""Vendor-specific objects of CiA 402 drives, as a data table (``vendors.toml``), not as code.

A drive is matched by its identity (0x1018 vendor-ID and product code). What CiA 402 leaves to
the vendor comes from its row: the manufacturer mode that applies a voltage demand open loop, the
objects of that demand, the winding temperature, the unit of the feed constant, and the prefix of
the actuator ids. A drive of a vendor not in the table is still tested, in the modes CiA 402
defines (cyclic synchronous torque).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from canopen.objectdictionary import ObjectDictionary

__all__ = ["DEFAULT_VENDORS", "Vendor", "VendorTableError", "load_vendors", "match_vendor"]

DEFAULT_VENDORS = Path(__file__).resolve().parent / "vendors.toml"


class VendorTableError(ValueError):
    """A vendor table that cannot be read; one line naming the file, the row and the key."""


@dataclass(frozen=True)
class Vendor:
    """One row of the vendor table (see ``vendors.toml`` for the meaning of each field)."""

    name: str
    vendor_id: int
    product_code: int | None = None
    id_prefix: str | None = None
    voltage_mode: int | None = None
    voltage_mode_bit: int | None = None
    voltage_demand: int | None = None
    voltage_applied: int | None = None
    volts_per_unit: float = 1e-3
    winding_temperature: int | None = None
    celsius_per_unit: float = 0.1
    feed_unit_m: float = 1e-6

    @property
    def prefix(self) -> str:
        """The actuator-id prefix: the table's, else ``V`` and the vendor-ID in hex."""
        return self.id_prefix or f"V{self.vendor_id:08X}"

    def missing_in(self, od: ObjectDictionary) -> list[str]:
        """This row's objects that the EDS lacks, as ``object 0x2000 (voltage_demand of <name>)``."""
        out = []
        for key in ("voltage_demand", "voltage_applied", "winding_temperature"):
            index = getattr(self, key)
            if index is not None and index not in od:
                out.append(f"object 0x{index:04X} ({key} of {self.name}, from the vendor table)")
        return out


UNKNOWN = Vendor(name="unknown vendor", vendor_id=0)

_INT_KEYS = (
    "vendor_id",
    "product_code",
    "voltage_mode",
    "voltage_demand",
    "voltage_applied",
    "winding_temperature",
)
_FLOAT_KEYS = ("volts_per_unit", "celsius_per_unit", "feed_unit_m")


def load_vendors(path: Path | str | None = None) -> list[Vendor]:
    """The rows of a vendor table (default: the shipped ``vendors.toml``).

    Raises
    ------
    VendorTableError
        The file is not TOML, or a row has an unknown key or a value of the wrong kind.
    """
    p = Path(path) if path is not None else DEFAULT_VENDORS
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise VendorTableError(f"{p}: cannot read the vendor table: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise VendorTableError(f"{p}: not TOML: {exc}") from None
    rows = data.get("vendor", [])
    if not isinstance(rows, list):
        raise VendorTableError(f"{p}: write each vendor as a [[vendor]] table")
    return [_row(p, n, row) for n, row in enumerate(rows, start=1)]


def _row(p: Path, n: int, row: Any) -> Vendor:
    where = f"{p}: [[vendor]] number {n}"
    if not isinstance(row, dict):
        raise VendorTableError(f"{where} is not a table")
    known = set(Vendor.__dataclass_fields__)
    unknown = sorted(set(row) - known)
    if unknown:
        raise VendorTableError(
            f"{where}: unknown key {unknown[0]!r}; the keys are {', '.join(sorted(known))}"
        )
    for key in ("name", "vendor_id"):
        if key not in row:
            raise VendorTableError(f"{where} needs {key}")
    for key in _INT_KEYS:
        if key in row and (not isinstance(row[key], int) or isinstance(row[key], bool)):
            raise VendorTableError(f"{where}: {key} must be an integer (e.g. 0x2000), got {row[key]!r}")
    for key in _FLOAT_KEYS:
        if key in row and (not isinstance(row[key], int | float) or not row[key] > 0):
            raise VendorTableError(f"{where}: {key} must be a number above 0, got {row[key]!r}")
    if row.get("voltage_mode") is not None and row.get("voltage_demand") is None:
        raise VendorTableError(f"{where}: a voltage_mode needs its voltage_demand object")
    if row.get("voltage_mode") is not None and not -128 <= row["voltage_mode"] <= -1:
        raise VendorTableError(
            f"{where}: voltage_mode must be a manufacturer-specific mode, -128 to -1, "
            f"got {row['voltage_mode']}"
        )
    return Vendor(**row)


def match_vendor(vendors: list[Vendor], vendor_id: int, product_code: int) -> Vendor:
    """The row for a drive's identity: its product's, else its vendor's, else `UNKNOWN`."""
    same = [v for v in vendors if v.vendor_id == vendor_id]
    for v in same:
        if v.product_code == product_code:
            return v
    for v in same:
        if v.product_code is None:
            return v
    return UNKNOWN

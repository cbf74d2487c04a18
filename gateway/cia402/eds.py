"""A drive's EDS, loaded with ``canopen.import_od`` and checked for the objects the profile uses.

The cia402 profile reads and writes a fixed set of objects (`REQUIRED`, and per test mode
`MODE_OBJECTS`); an EDS that does not load, or lacks one of them, is refused with a one-line
`EdsError` naming the file and the object, before any drive is touched.
"""

from __future__ import annotations

from pathlib import Path

import canopen
from canopen.objectdictionary import ObjectDictionary, ObjectDictionaryError

__all__ = ["DEFAULT_EDS", "MODE_OBJECTS", "REQUIRED", "EdsError", "load_eds", "missing_objects"]

DEFAULT_EDS = Path(__file__).resolve().parent.parent / "ema-drive.eds"
"""The EDS of the simulated drive, shipped with the gateway (``gateway/ema-drive.eds``)."""

REQUIRED: dict[tuple[int, int | None], str] = {
    (0x1000, None): "device type",
    (0x1017, None): "producer heartbeat time",
    (0x1018, 1): "identity: vendor-ID",
    (0x1018, 2): "identity: product code",
    (0x1018, 4): "identity: serial number",
    (0x1400, 1): "RPDO 1 communication parameter",
    (0x1600, 0): "RPDO 1 mapping",
    (0x1800, 1): "TPDO 1 communication parameter",
    (0x1801, 1): "TPDO 2 communication parameter",
    (0x1802, 1): "TPDO 3 communication parameter",
    (0x1A00, 0): "TPDO 1 mapping",
    (0x1A01, 0): "TPDO 2 mapping",
    (0x1A02, 0): "TPDO 3 mapping",
    (0x6040, None): "controlword",
    (0x6041, None): "statusword",
    (0x6060, None): "modes of operation",
    (0x6061, None): "modes of operation display",
    (0x6064, None): "position actual value",
    (0x606C, None): "velocity actual value",
    (0x6073, None): "max current",
    (0x6075, None): "motor rated current",
    (0x6079, None): "DC link circuit voltage",
    (0x6091, 1): "gear ratio: motor revolutions",
    (0x6091, 2): "gear ratio: shaft revolutions",
    (0x6092, 1): "feed constant: feed",
    (0x6092, 2): "feed constant: shaft revolutions",
    (0x6502, None): "supported drive modes",
}
"""Objects every test reads or writes, with what they are."""

MODE_OBJECTS: dict[str, dict[tuple[int, int | None], str]] = {
    "cst": {
        (0x6071, None): "target torque",
        (0x6074, None): "torque demand",
        (0x6076, None): "motor rated torque",
    },
    "voltage": {},  # the vendor's objects (vendors.toml), checked against the EDS by `vendors`
}
"""Objects of the cyclic synchronous torque test, and of the manufacturer voltage test."""


class EdsError(ValueError):
    """An EDS the profile cannot use; the message names the file and the object, in one line."""


def load_eds(path: Path | str | None = None, node_id: int | None = None) -> ObjectDictionary:
    """Read an EDS and check that it has every object of `REQUIRED`.

    Parameters
    ----------
    path : Path or str, optional
        The EDS (default: `DEFAULT_EDS`).
    node_id : int, optional
        Node id that ``$NODEID`` stands for in the file.

    Raises
    ------
    EdsError
        The file cannot be read or parsed, or it lacks a required object.
    """
    p = Path(path) if path is not None else DEFAULT_EDS
    if p.suffix.lower() not in (".eds", ".dcf"):
        raise EdsError(f"{p}: an EDS file ends in .eds (or a DCF in .dcf)")
    if not p.is_file():
        raise EdsError(f"{p}: no such EDS file")
    try:
        od = canopen.import_od(str(p), node_id)
    except (ObjectDictionaryError, ValueError, KeyError, OSError, UnicodeDecodeError) as exc:
        raise EdsError(f"{p} does not load as an EDS: {_first_line(exc)}") from None
    except Exception as exc:  # configparser errors for a file that is not INI at all
        raise EdsError(f"{p} does not load as an EDS: {type(exc).__name__}: {_first_line(exc)}") from None
    missing = missing_objects(od, REQUIRED)
    if 0x6078 not in od and 0x6077 not in od:
        missing.append("object 0x6078 (current actual value) or 0x6077 (torque actual value)")
    if missing:
        raise EdsError(f"{p} lacks {missing[0]}, which the cia402 profile needs" + _more(missing))
    return od


def missing_objects(od: ObjectDictionary, wanted: dict[tuple[int, int | None], str]) -> list[str]:
    """The objects of ``wanted`` that ``od`` lacks, each as ``object 0x6064 (position actual value)``."""
    out = []
    for (index, sub), what in wanted.items():
        if not _has(od, index, sub):
            where = f"0x{index:04X}" if sub is None else f"0x{index:04X} sub {sub}"
            out.append(f"object {where} ({what})")
    return out


def _has(od: ObjectDictionary, index: int, sub: int | None) -> bool:
    if index not in od:
        return False
    if sub is None:
        return True
    obj = od[index]
    try:
        return sub in obj  # type: ignore[operator]
    except TypeError:
        return False


def _more(missing: list[str]) -> str:
    return f" (and {len(missing) - 1} more: {', '.join(missing[1:4])})" if len(missing) > 1 else ""


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__

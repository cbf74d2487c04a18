"""Reading a test record file: the file's bytes (`contract.record`), parsed by the fast reader."""

from __future__ import annotations

from pathlib import Path

from actuator.identification.record_parser import parse_record_bytes
from contract.record import TestRecord, read_record_file

__all__ = ["load_record"]


def load_record(path: Path) -> TestRecord:
    """Read and validate a record file, signals as float64 arrays; `RecordError` in one line."""
    return parse_record_bytes(read_record_file(path))

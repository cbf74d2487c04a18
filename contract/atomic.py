"""One way to write a file: all of it or none of it, on the disk before the call returns.

Every file the product writes (records, spool items, exports, figures, CAN logs, keys) goes
through `write_atomic`: the bytes go to a temporary file next to the target, which is flushed
and fsynced, renamed over the target (a rename is atomic on POSIX), and the directory entry is
fsynced too. After a crash at any point the target holds its old content or the new, never a part.

>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> write_json(d / "a.json", {"x": 1.5})
>>> (d / "a.json").read_text()
'{"x":1.5}\\n'
>>> sorted(p.name for p in d.iterdir())  # no temporary file left behind
['a.json']
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["TMP_PREFIX", "fsync_dir", "temporary_for", "write_atomic", "write_json", "write_with"]

TMP_PREFIX = ".tmp-"
"""The name prefix of a write in progress (a reader of a directory skips such files)."""


def temporary_for(path: Path) -> Path:
    """The temporary file a write of ``path`` goes through (same directory, hidden name)."""
    return path.with_name(f"{TMP_PREFIX}{path.name}")


def fsync_dir(directory: Path) -> None:
    """Flush a directory's entries (a rename in it) to the disk, where the platform allows it."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # some platforms cannot open a directory: the rename is still atomic
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_with(path: Path, write: Callable[[Path], None]) -> Path:
    """Let ``write`` fill the temporary file, then fsync it and rename it over ``path``.

    For writers that want a file name rather than bytes (a CAN log, a figure); the temporary file
    is removed if ``write`` raises.
    """
    path = Path(path)
    tmp = temporary_for(path)
    try:
        write(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except Exception:  # an error (disk full...): no temporary file left; a kill leaves one, skipped
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)
    return path


def write_atomic(path: Path, data: bytes | str) -> Path:
    """Write ``data`` (text is UTF-8) to ``path`` so that a crash leaves the old file or the new."""
    payload = data.encode("utf-8") if isinstance(data, str) else data
    path = Path(path)
    tmp = temporary_for(path)
    try:
        with open(tmp, "wb") as f:
            f.write(payload)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except Exception:  # an error (disk full...): no temporary file left; a kill leaves one, skipped
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)
    return path


def write_json(path: Path, data: Any) -> None:
    """Write strict JSON (no NaN or Infinity), compact, with a final newline, atomically.

    Raises
    ------
    ValueError
        If ``data`` holds a NaN or an infinity (strict JSON has neither; write ``null``).
    """
    write_atomic(path, json.dumps(data, separators=(",", ":"), allow_nan=False) + "\n")

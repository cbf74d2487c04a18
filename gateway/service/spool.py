"""Store-and-forward: the gateway's spool directory.

Every captured record is written here (atomically) before any upload is tried, and removed only
after the backend has confirmed it; the answer to an on-demand test request waits here too,
behind its test. Items are numbered in the order they were spooled and go up in that order.

Crash safety, step by step:

- an item is written to a hidden temporary file, flushed to disk, then renamed to its final name
  (a rename is atomic), and the directory entry is flushed: after a crash the item is either
  wholly there or not there at all; left-over temporary files are deleted at start;
- an item is removed only after the backend answered 200/201 for it; a crash between the answer
  and the removal uploads it again on restart, and the backend, idempotent on ``test_uid``,
  answers 200 without storing it twice;
- a file that cannot be read back (corrupted, truncated by a disk fault) is moved to
  ``quarantine/`` with a ``.reason`` file beside it, and the rest goes on.

Every file is strict JSON (RFC 8259): a non-finite number (NaN, +/-inf), which JSON cannot
express, is written as ``null`` (`strict_json`), so the backend and any other reader can parse
what the spool sends.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from actuator.identification.record_parser import parse_record
from contract.atomic import fsync_dir, write_atomic
from contract.loop_record import LoopRecordError, parse_loop_record
from contract.record import RecordError

__all__ = ["Spool", "SpoolCorruptError", "SpoolItem", "strict_json"]

log = logging.getLogger(__name__)

_NAME = re.compile(r"^(\d{10})-(test|loop|complete)-([A-Za-z0-9-]+)\.json$")
Kind = Literal["test", "loop", "complete"]
_KINDS: dict[str, Kind] = {"test": "test", "loop": "loop", "complete": "complete"}


class SpoolCorruptError(ValueError):
    """A spool file that cannot be read back; the message says what is wrong (one line)."""


@dataclass(frozen=True)
class SpoolItem:
    """One spooled item: a test record or the completion of a test request.

    Attributes
    ----------
    path : Path
        Its file.
    seq : int
        Its place in the upload order.
    kind : {"test", "loop", "complete"}
        A test record (``ema.test/1``), a closed-loop test record (``ema.loop/1``), or the answer
        to a test request.
    key : str
        The test's ``test_uid``, or the request id.
    """

    path: Path
    seq: int
    kind: Kind
    key: str


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def strict_json(body: Any) -> bytes:
    """``body`` as strict, compact JSON: non-finite numbers become ``null`` (JSON has no NaN).

    Raises
    ------
    TypeError
        If ``body`` holds something JSON cannot represent (not a number, string, list, dict, ...).
    """
    return json.dumps(_finite(body), separators=(",", ":"), allow_nan=False).encode()


class Spool:
    """The spool directory.

    Parameters
    ----------
    directory : Path
        Created if missing; ``quarantine/`` and ``failures.jsonl`` live inside it.
    """

    def __init__(self, directory: Path) -> None:
        self.dir = Path(directory)
        self.quarantine_dir = self.dir / "quarantine"
        try:
            self.quarantine_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OSError(f"cannot use the spool directory {self.dir}: {exc.strerror or exc}") from None
        for stale in self.dir.glob(".tmp-*"):
            # a write that never completed: its item was never in the spool
            stale.unlink(missing_ok=True)
        self._seq = max((item.seq for item in self.pending()), default=0)

    # --- writing ------------------------------------------------------------------------------

    def _put(self, kind: Kind, key: str, body: dict[str, Any]) -> SpoolItem:
        self._seq += 1
        path = self.dir / f"{self._seq:010d}-{kind}-{key}.json"
        write_atomic(path, strict_json(body))
        return SpoolItem(path, self._seq, kind, key)

    def put_test(self, record: dict[str, Any]) -> SpoolItem:
        """Spool a test record (``ema.test/1``); returns its item."""
        return self._put("test", str(record["test_uid"]), record)

    def put_loop(self, record: dict[str, Any]) -> SpoolItem:
        """Spool a closed-loop test record (``ema.loop/1``); returns its item."""
        return self._put("loop", str(record["test_uid"]), record)

    def put_completion(self, request_id: int, ok: bool, test_uid: str | None, detail: str) -> SpoolItem:
        """Spool the answer to test request ``request_id`` (it goes up after the tests before it)."""
        body = {"request_id": request_id, "ok": ok, "test_uid": test_uid, "detail": detail}
        return self._put("complete", str(request_id), body)

    def record_failure(self, entry: dict[str, Any]) -> None:
        """Append a failed test (actuator, reason, attempts, time) to ``failures.jsonl``."""
        line = (
            json.dumps(_finite(entry), separators=(",", ":"), default=str, allow_nan=False) + "\n"
        ).encode()
        with open(self.dir / "failures.jsonl", "ab") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())

    def failures(self) -> list[dict[str, Any]]:
        """The recorded failures, oldest first."""
        path = self.dir / "failures.jsonl"
        if not path.exists():
            return []
        return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]

    # --- reading ------------------------------------------------------------------------------

    def pending(self) -> list[SpoolItem]:
        """Items waiting for the backend, in upload order."""
        items = []
        for path in self.dir.iterdir():
            m = _NAME.match(path.name)
            if m and path.is_file():
                kind: Kind = _KINDS[m.group(2)]
                items.append(SpoolItem(path, int(m.group(1)), kind, m.group(3)))
        return sorted(items, key=lambda it: it.seq)

    def __len__(self) -> int:
        return len(self.pending())

    def load(self, item: SpoolItem) -> dict[str, Any]:
        """The item's content, checked.

        A file with ``NaN`` or ``Infinity`` literals (not JSON; an older gateway wrote them) is
        rewritten with ``null`` in their place before it is returned.

        Raises
        ------
        SpoolCorruptError
            If the file is not JSON, or not what its name says (a record with another uid).
        """
        non_finite: list[str] = []

        def constant(name: str) -> None:  # NaN, Infinity, -Infinity: not JSON
            non_finite.append(name)

        try:
            data = json.loads(item.path.read_bytes(), parse_constant=constant)
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise SpoolCorruptError(f"{item.path.name} cannot be read back: {exc}") from None
        if not isinstance(data, dict):
            raise SpoolCorruptError(f"{item.path.name} holds no JSON object")
        if non_finite:
            # written by an older gateway: the file goes up as it is, so make it strict JSON now
            self.rewrite(item, data)
            log.info("spool: %s had %d non-finite number(s), now null", item.path.name, len(non_finite))
        if item.kind == "test":
            try:
                record = parse_record(data)
            except RecordError as exc:
                raise SpoolCorruptError(f"{item.path.name} is not a valid test record: {exc}") from None
            if str(record.test_uid) != item.key:
                raise SpoolCorruptError(f"{item.path.name} holds test {record.test_uid}, not {item.key}")
        elif item.kind == "loop":
            try:
                loop = parse_loop_record(data)
            except LoopRecordError as exc:
                raise SpoolCorruptError(f"{item.path.name} is not a valid loop record: {exc}") from None
            if str(loop.test_uid) != item.key:
                raise SpoolCorruptError(f"{item.path.name} holds test {loop.test_uid}, not {item.key}")
        elif not isinstance(data.get("request_id"), int) or not isinstance(data.get("ok"), bool):
            raise SpoolCorruptError(f"{item.path.name} is not a test-request completion")
        return data

    # --- removing -----------------------------------------------------------------------------

    def remove(self, item: SpoolItem) -> None:
        """Delete an item the backend has confirmed."""
        item.path.unlink(missing_ok=True)
        fsync_dir(self.dir)

    def quarantine(self, item: SpoolItem, reason: str) -> Path:
        """Move an item aside with its reason; returns its new path."""
        target = self.quarantine_dir / item.path.name
        write_atomic(target.with_name(target.name + ".reason"), (reason + "\n").encode())
        os.replace(item.path, target)
        fsync_dir(self.dir)
        log.warning("spool: %s moved to %s: %s", item.path.name, self.quarantine_dir, reason)
        return target

    def rewrite(self, item: SpoolItem, body: dict[str, Any]) -> None:
        """Replace an item's content in place (atomically), keeping its place in the order."""
        write_atomic(item.path, strict_json(body))

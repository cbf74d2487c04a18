"""The spool directory: atomic writes, order across restarts, corrupted files quarantined.

Oracles: the directory's content after each step (what a restarted gateway would find), and the
records themselves read back byte for byte.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest

from actuator.identification.perturbation import run_test
from actuator.identification.records import record_from_trajectory
from actuator.model.params import REFERENCE
from gateway.service.spool import Spool, SpoolCorruptError


def make_records(n: int, actuator_id: str = "EMA-0001", duration_s: float = 1.0) -> list[dict[str, Any]]:
    """``n`` distinct simulated records (uids derived from their content), oldest first."""
    from datetime import UTC, datetime, timedelta

    t0 = datetime(2026, 3, 1, tzinfo=UTC)
    return [
        record_from_trajectory(
            run_test(REFERENCE, seed=k, duration_s=duration_s),
            1000.0,
            actuator_id=actuator_id,
            started_at=t0 + timedelta(hours=k),
        )
        for k in range(n)
    ]


class Crash(BaseException):
    """A simulated kill: not an Exception, so nothing on the way catches it."""


def test_items_come_back_in_order_and_the_order_survives_a_restart(tmp_path: Path) -> None:
    recs = make_records(4)
    spool = Spool(tmp_path)
    for r in recs[:3]:
        spool.put_test(r)
    spool.put_completion(7, True, recs[2]["test_uid"], "done")
    again = Spool(tmp_path)  # a restarted gateway
    again.put_test(recs[3])
    items = again.pending()
    assert [(i.seq, i.kind) for i in items] == [
        (1, "test"),
        (2, "test"),
        (3, "test"),
        (4, "complete"),
        (5, "test"),
    ]
    assert [i.key for i in items if i.kind == "test"] == [r["test_uid"] for r in recs]
    assert again.load(items[0]) == json.loads(json.dumps(recs[0]))
    assert again.load(items[3]) == {
        "request_id": 7,
        "ok": True,
        "test_uid": recs[2]["test_uid"],
        "detail": "done",
    }


def test_a_write_cut_short_leaves_no_item_and_is_cleaned_at_start(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (rec,) = make_records(1)
    spool = Spool(tmp_path)

    def killed(src: Any, dst: Any) -> None:
        raise Crash

    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(Crash):
        spool.put_test(rec)
    monkeypatch.undo()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".tmp-")]  # the torn write
    restarted = Spool(tmp_path)
    assert restarted.pending() == []
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".tmp-")]


def test_a_corrupted_file_is_quarantined_with_its_reason(tmp_path: Path) -> None:
    recs = make_records(3)
    spool = Spool(tmp_path)
    items = [spool.put_test(r) for r in recs]
    items[1].path.write_bytes(items[1].path.read_bytes()[:5000])  # truncated by a disk fault
    with pytest.raises(SpoolCorruptError, match="cannot be read back"):
        spool.load(items[1])
    other = json.loads(items[2].path.read_text())
    other["test_uid"] = recs[0]["test_uid"]
    items[2].path.write_text(json.dumps(other))
    with pytest.raises(
        SpoolCorruptError, match=f"holds test {recs[0]['test_uid']}, not {recs[2]['test_uid']}"
    ):
        spool.load(items[2])
    moved = spool.quarantine(items[1], "cannot be read back: truncated")
    assert moved.parent == tmp_path / "quarantine"
    assert (tmp_path / "quarantine" / (items[1].path.name + ".reason")).read_text() == (
        "cannot be read back: truncated\n"
    )
    assert [i.key for i in spool.pending()] == [recs[0]["test_uid"], recs[2]["test_uid"]]


def test_an_unusable_spool_directory_is_one_line(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(OSError, match="cannot use the spool directory") as info:
        Spool(blocker / "spool")
    assert "\n" not in str(info.value)


def _strict_loads(raw: bytes) -> Any:
    def refuse(name: str) -> None:
        raise ValueError(f"{name} is not JSON")

    return json.loads(raw, parse_constant=refuse)


def test_the_spool_writes_strict_json_non_finite_numbers_as_null(tmp_path: Path) -> None:
    record = make_records(1)[0]
    record["signals"]["i"][5] = float("nan")
    record["signals"]["w"][7] = float("inf")
    record["known"] = {"Ke": float("-inf")}
    spool = Spool(tmp_path)
    item = spool.put_test(record)
    raw = item.path.read_bytes()
    assert b"NaN" not in raw and b"Infinity" not in raw
    body = _strict_loads(raw)  # a strict parser (RFC 8259) reads it
    assert body["signals"]["i"][5] is None and body["signals"]["w"][7] is None
    assert body["known"] == {"Ke": None}
    assert body["signals"]["i"][4] == record["signals"]["i"][4]  # the rest as it was
    spool.record_failure({"actuator_id": "EMA-0001", "reason": "r", "value": float("nan")})
    (line,) = (tmp_path / "failures.jsonl").read_bytes().splitlines()
    assert _strict_loads(line)["value"] is None


def test_a_spooled_file_with_nan_literals_is_made_strict_before_it_goes_up(tmp_path: Path) -> None:
    record = make_records(1)[0]
    spool = Spool(tmp_path)
    item = spool.put_test(record)
    # what an older gateway wrote: json.dumps with its default allow_nan=True
    record["signals"]["x"][3] = float("nan")
    item.path.write_bytes(json.dumps(record).encode())
    assert b"NaN" in item.path.read_bytes()
    loaded = spool.load(item)
    assert loaded["signals"]["x"][3] is None
    assert _strict_loads(item.path.read_bytes())["signals"]["x"][3] is None

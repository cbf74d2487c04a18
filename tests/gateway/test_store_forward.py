"""Store and forward against the real backend: killed at any moment, backend down and back.

Oracle: the backend's own count of tests and its list of test uids, against what the gateway
produced. Nothing may be lost (every spooled record arrives) and nothing doubled (the count
equals the number of distinct records), whatever the moment of the crash.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from backend.server_thread import ServerThread
from gateway.clock import SimClock
from gateway.service import spool as spool_module
from gateway.service.spool import Spool
from gateway.service.uploader import Backend, Uploader
from tests.gateway.conftest import LiveBackend, make_backend_db
from tests.gateway.test_spool import Crash, make_records

ROOT = Path(__file__).resolve().parents[2]


def _uids_at(backend: LiveBackend, actuator_id: str) -> list[str]:
    with backend.client("viewer") as c:
        r = c.get(f"/actuators/{actuator_id}/tests", params={"limit": 500})
        if r.status_code == 404:
            return []
        return [t["test_uid"] for t in r.json()["data"]]


def _crash_on(obj: Any, name: str, *, after: bool, on_call: int = 2) -> Callable[[], None]:
    """Make ``obj.name`` crash on its ``on_call``-th call, before or after doing its work."""
    real = getattr(obj, name)
    calls = {"n": 0}

    def wrapped(*a: Any, **kw: Any) -> Any:
        calls["n"] += 1
        if calls["n"] == on_call and not after:
            raise Crash
        out = real(*a, **kw)
        if calls["n"] == on_call and after:
            raise Crash
        return out

    setattr(obj, name, wrapped)
    return lambda: setattr(obj, name, real)


@pytest.mark.parametrize(
    ("where", "target", "name", "after"),
    [
        ("after the spool write, before the upload", Backend, "upload", False),
        ("after the backend stored it, before the answer was read", Backend, "upload", True),
        ("after the answer, before the removal", Spool, "remove", False),
        ("in the removal, before the directory was flushed", spool_module, "fsync_dir", False),
    ],
)
def test_a_crash_at_any_step_loses_nothing_and_doubles_nothing(
    backend: LiveBackend, tmp_path: Path, where: str, target: Any, name: str, after: bool
) -> None:
    recs = make_records(3, actuator_id="EMA-0100")
    spool = Spool(tmp_path / "spool")
    for r in recs:
        spool.put_test(r)
    up = Uploader(spool, backend.gateway(), SimClock())
    # the spool's own fsync_dir: the second call made while uploading (the second removal)
    undo = _crash_on(target, name, after=after, on_call=2)
    try:
        with pytest.raises(Crash):
            up.drain()
    finally:
        undo()
    # restart: a new process finds the spool as the crash left it
    restarted = Uploader(Spool(tmp_path / "spool"), backend.gateway(), SimClock())
    report = restarted.drain()
    assert report.error is None and report.waiting == 0, where
    uids = _uids_at(backend, "EMA-0100")
    assert sorted(uids) == sorted(r["test_uid"] for r in recs), where
    assert backend.count_tests() == 3, where


def test_the_backend_stopped_during_uploads_and_restarted(tmp_path: Path) -> None:
    settings, keys = make_backend_db(tmp_path)
    recs = make_records(6, actuator_id="EMA-0200")
    spool = Spool(tmp_path / "spool")
    clock = SimClock()
    first = ServerThread(settings)
    port = int(first.url.rsplit(":", 1)[1])
    with first as url:
        up = Uploader(spool, Backend(url, keys["gateway"]), clock)
        for r in recs[:3]:
            spool.put_test(r)
        assert len(up.drain().uploaded) == 3
    for r in recs[3:]:
        spool.put_test(r)
    report = up.drain()
    assert report.uploaded == [] and report.waiting == 3 and "unreachable" in (report.error or "")
    with ServerThread(settings, port=port) as url:  # the same address, a new server process
        clock.advance(up.next_try - clock.monotonic())
        report = up.drain()
        assert report.error is None and report.uploaded == [r["test_uid"] for r in recs[3:]]
        live = LiveBackend(url, keys, settings)
        assert live.count_tests() == 6
        with live.client("viewer") as c:
            tests = c.get("/actuators/EMA-0200/tests", params={"limit": 50}).json()["data"]
        by_arrival = [t["test_uid"] for t in sorted(tests, key=lambda t: t["received_at"])]
        assert by_arrival == [r["test_uid"] for r in recs]  # they went up in the order produced


def test_a_corrupted_spool_file_is_quarantined_and_the_rest_uploaded(
    backend: LiveBackend, tmp_path: Path
) -> None:
    recs = make_records(3, actuator_id="EMA-0300")
    spool = Spool(tmp_path / "spool")
    items = [spool.put_test(r) for r in recs]
    items[1].path.write_text('{"schema": "ema.test/1", "test_uid": ')  # torn by a disk fault
    report = Uploader(spool, backend.gateway(), SimClock()).drain()
    assert report.uploaded == [recs[0]["test_uid"], recs[2]["test_uid"]]
    assert report.quarantined == [items[1].path.name] and report.waiting == 0
    reason = (spool.quarantine_dir / f"{items[1].path.name}.reason").read_text()
    assert reason.startswith(f"{items[1].path.name} cannot be read back")
    assert sorted(_uids_at(backend, "EMA-0300")) == sorted([recs[0]["test_uid"], recs[2]["test_uid"]])


CHILD = r"""
import sys
from gateway.clock import SystemClock
from gateway.service.spool import Spool
from gateway.service.uploader import Backend, Uploader
from tests.gateway.test_spool import make_records
spool_dir, url, key, first, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5])
spool = Spool(spool_dir)
up = Uploader(spool, Backend(url, key), SystemClock())
recs = make_records(first + n, actuator_id="EMA-0400", duration_s=0.5)[first:]
print("started", flush=True)
for r in recs:
    spool.put_test(r)
    print("spooled", r["test_uid"], flush=True)
    for uid in up.drain(force=True).uploaded:
        print("uploaded", uid, flush=True)
while len(spool):
    up.drain(force=True)
print("done", flush=True)
"""


def test_a_gateway_killed_with_sigkill_and_restarted_loses_and_doubles_nothing(
    backend: LiveBackend, tmp_path: Path
) -> None:
    spool_dir = tmp_path / "spool"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    spooled: set[str] = set()
    # Kill each run at a different point of its pipeline: right after it spooled its k-th record
    # (the upload is on its way) or after it reported an upload (the removal is on its way).
    kills = [("spooled", 1), ("uploaded", 2), ("spooled", 3), None]
    for run, kill in enumerate(kills):
        proc = subprocess.Popen(
            [
                sys.executable,
                "-c",
                CHILD,
                str(spool_dir),
                backend.url,
                backend.keys["gateway"],
                str(5 * run),
                "5",
            ],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert proc.stdout is not None
        seen = {"spooled": 0, "uploaded": 0}
        for line in proc.stdout:
            word, *rest = line.split()
            if word == "spooled":
                spooled.add(rest[0])
            if word in seen:
                seen[word] += 1
                if kill is not None and (word, seen[word]) == kill:
                    proc.send_signal(signal.SIGKILL)
                    break
        proc.wait(timeout=60)
        assert proc.returncode == (-signal.SIGKILL if kill else 0), (run, kill)
    at_backend = _uids_at(backend, "EMA-0400")
    assert len(at_backend) == len(set(at_backend)) == backend.count_tests()  # nothing doubled
    assert spooled <= set(at_backend)  # nothing that reached the spool was lost
    possible = {r["test_uid"] for r in make_records(20, actuator_id="EMA-0400", duration_s=0.5)}
    assert set(at_backend) <= possible
    assert len(Spool(spool_dir)) == 0

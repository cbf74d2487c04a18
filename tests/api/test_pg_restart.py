"""PostgreSQL fault injection: the database restarts while a gateway uploads; nothing is lost.

The test starts a PostgreSQL cluster of its own (``initdb`` + ``pg_ctl`` in a scratch folder, on a
free loopback port; not the machine's cluster), the backend on it, and the gateway's uploader
draining its spool in a thread. The cluster is stopped (``pg_ctl stop -m fast``) and started
again while records keep arriving. Oracles: every answer is 200, 201 or 503; each 503 carries
Retry-After and the uploader waits that long (on its simulated clock); after the restart the
spool empties and the database holds every record exactly once.
"""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import pytest
from sqlalchemy import select

from backend.auth import create_key
from backend.config import Settings
from backend.errors import DB_RETRY_AFTER_S
from backend.server_thread import ServerThread
from db.migrate import upgrade
from db.models import TestRun
from db.session import make_engine, make_sessionmaker
from gateway.clock import SimClock
from gateway.service.spool import Spool
from gateway.service.uploader import Backend, Backoff, Uploader
from tests.gateway.test_spool import make_records

BINDIR = sorted(glob.glob("/usr/lib/postgresql/*/bin"))


class Cluster:
    """A throw-away PostgreSQL cluster run by the ``postgres`` user when the test runs as root."""

    def __init__(self, root: Path) -> None:
        self.bin = Path(BINDIR[-1])
        self.data = root / "data"
        self.log = root / "server.log"
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        self.root = root
        self.url = f"postgresql://postgres@127.0.0.1:{self.port}/postgres"
        self._as = ["runuser", "-u", "postgres", "--"] if os.geteuid() == 0 else []

    def run(self, *args: str) -> None:
        subprocess.run([*self._as, *args], check=True, capture_output=True, timeout=120)

    def init(self) -> None:
        self.run(
            str(self.bin / "initdb"), "-D", str(self.data), "-U", "postgres", "--auth=trust", "-E", "UTF8"
        )

    def start(self) -> None:
        opts = f"-p {self.port} -k {self.root} -c listen_addresses=127.0.0.1 -c fsync=off"
        self.run(
            str(self.bin / "pg_ctl"), "-D", str(self.data), "-l", str(self.log), "-o", opts, "-w", "start"
        )

    def stop(self, mode: str = "fast") -> None:
        self.run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-m", mode, "-w", "stop")


@pytest.fixture
def cluster() -> Iterator[Cluster]:
    if not BINDIR:
        pytest.skip("needs PostgreSQL's server binaries (apt-get install postgresql)")
    root = Path(tempfile.mkdtemp(prefix="ema-pg-"))
    if os.geteuid() == 0:
        shutil.chown(root, "postgres", "postgres")
    c = Cluster(root)
    try:
        c.init()
        c.start()
        yield c
    finally:
        subprocess.run([*c._as, str(c.bin / "pg_ctl"), "-D", str(c.data), "-m", "immediate", "stop"],
                       capture_output=True, timeout=60)  # fmt: skip
        shutil.rmtree(root, ignore_errors=True)


class Counting(httpx.BaseTransport):
    """An HTTP transport that counts the answers and remembers each 503's Retry-After."""

    def __init__(self) -> None:
        self.inner = httpx.HTTPTransport()
        self.codes: Counter[int] = Counter()
        self.retry_after: list[str | None] = []

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        r = self.inner.handle_request(request)
        self.codes[r.status_code] += 1
        if r.status_code == 503:
            self.retry_after.append(r.headers.get("Retry-After"))
        return r

    def close(self) -> None:
        self.inner.close()


def _until(what: Callable[[], bool], timeout_s: float, why: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not what():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out: {why}")
        time.sleep(0.05)


def test_uploads_survive_a_database_restart(cluster: Cluster, tmp_path: Path) -> None:
    engine = make_engine(cluster.url)
    upgrade(engine)
    with make_sessionmaker(engine)() as session:
        key = create_key(session, "gateway", "gw-fault")
        session.commit()
    records = make_records(12, actuator_id="EMA-PGR")
    settings = Settings(data_dir=tmp_path, database_url=cluster.url, analysis_workers=0)
    transport = Counting()
    clock = SimClock()
    waits: list[tuple[float, float]] = []  # (Retry-After, the wait the uploader chose) [s]
    stop = threading.Event()
    failure: list[BaseException] = []
    spool = Spool(tmp_path / "spool")

    with ServerThread(settings) as url:
        uploader = Uploader(
            spool, Backend(url, key, transport=transport), clock, backoff=Backoff(base_s=60.0, cap_s=600.0)
        )

        def gateway() -> None:  # the gateway's upload loop, its waits on simulated time
            try:
                while not stop.is_set():
                    if uploader.due:
                        report = uploader.drain()
                        if report.retry_after_s is not None:
                            waits.append((report.retry_after_s, uploader.next_try - clock.monotonic()))
                    else:
                        clock.advance(uploader.next_try - clock.monotonic())
                    time.sleep(0.05)
            except BaseException as exc:  # pragma: no cover - reported below
                failure.append(exc)

        thread = threading.Thread(target=gateway, daemon=True)
        thread.start()
        try:
            for r in records[:4]:
                spool.put_test(r)
            _until(lambda: len(spool) == 0, 60, "the first uploads")
            cluster.stop("fast")
            for r in records[4:8]:
                spool.put_test(r)
            _until(lambda: transport.codes[503] >= 3, 60, "503s while the database is down")
            assert len(spool) == 4, "the spool holds the uploads of the outage"
            cluster.start()
            for r in records[8:]:
                spool.put_test(r)
            _until(lambda: len(spool) == 0, 60, "the uploads after the restart")
        finally:
            stop.set()
            thread.join(timeout=30)
        assert not failure, failure
    transport.close()

    assert set(transport.codes) <= {200, 201, 503}, transport.codes
    assert transport.codes[201] == len(records), "each record stored by one upload"
    assert transport.retry_after and set(transport.retry_after) == {str(DB_RETRY_AFTER_S)}
    assert waits and all(ra == DB_RETRY_AFTER_S and ra <= w <= 1.25 * ra for ra, w in waits)
    with make_sessionmaker(engine)() as session:
        stored = list(session.scalars(select(TestRun.test_uid)))
    engine.dispose()
    assert sorted(stored) == sorted(r["test_uid"] for r in records), "0 lost, none twice"
    assert not any(spool.dir.glob("quarantine/*")), "nothing refused"
    print(
        f"\nfault injection: {len(records)} uploads, answers {dict(transport.codes)}, "
        f"{len(stored)} stored, lost {len(records) - len(stored)}"
    )

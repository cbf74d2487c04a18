"""`ema serve --workers 2` on PostgreSQL: concurrent uploads to the same actuators through two
server processes lose nothing and duplicate nothing (the actuator row lock serialises them)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

from backend.auth import create_key
from backend.server_thread import wait_until_up
from db.session import make_engine, make_sessionmaker
from tests.api.conftest import make_record

EMA = str(Path(sys.executable).with_name("ema"))


def test_two_server_processes_on_postgresql(pg_url: str, tmp_path: Path) -> None:
    from sqlalchemy import text

    from db.models import Base

    engine = make_engine(pg_url)
    with engine.begin() as conn:
        conn.execute(
            text(
                f"TRUNCATE {', '.join(t.name for t in Base.metadata.sorted_tables)} RESTART IDENTITY CASCADE"
            )
        )
    with make_sessionmaker(engine)() as session:
        key = create_key(session, "gateway")
        session.commit()
    engine.dispose()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "EMA_DATABASE_URL": pg_url, "EMA_ANALYSIS_WORKERS": "0"}
    proc = subprocess.Popen(
        [EMA, "serve", "--port", str(port), "--workers", "2", "--log-level", "warning"], env=env
    )
    base = f"http://127.0.0.1:{port}"
    try:
        wait_until_up(base, proc, timeout_s=180)
        records = [make_record(seed, actuator_id=f"EMA-W{seed % 2}") for seed in range(14)]
        bodies = [json.dumps(r) for r in records] + [json.dumps(records[3])]
        headers = {"Authorization": f"Bearer {key}", "Content-Type": "application/json"}
        with (
            httpx.Client(base_url=base, headers=headers, timeout=60) as client,
            ThreadPoolExecutor(8) as pool,
        ):
            codes = sorted(pool.map(lambda b: client.post("/api/v1/tests", content=b).status_code, bodies))
            assert codes == [200] + [201] * 14
            for n in range(2):
                a = client.get(f"/api/v1/actuators/EMA-W{n}").json()
                assert a["tests_count"] == 7 and a["baseline"]["state"] == "active" and a["status"] == "ok"
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_workers_refuse_sqlite(tmp_path: Path) -> None:
    r = subprocess.run([EMA, "serve", "--workers", "2", "--db", f"sqlite:///{tmp_path}/x.db"],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2 and "needs PostgreSQL" in r.stderr

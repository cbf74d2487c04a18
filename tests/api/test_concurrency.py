"""Concurrent uploads over real HTTP (uvicorn on loopback, worker processes) lose nothing."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

from backend.auth import create_key
from backend.config import Settings
from backend.server_thread import ServerThread
from db.migrate import upgrade
from db.session import make_engine, make_sessionmaker
from tests.api.conftest import make_record


def test_concurrent_uploads_lose_nothing(db_url: str, tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, database_url=db_url, analysis_workers=2)
    engine = make_engine(db_url)
    upgrade(engine)
    with make_sessionmaker(engine)() as session:
        key = create_key(session, "gateway")
        session.commit()
    engine.dispose()
    records = [make_record(seed, actuator_id=f"EMA-C{seed % 3}") for seed in range(18)]
    bodies = [json.dumps(r) for r in records] + [
        json.dumps(records[0]),
        json.dumps(records[7]),
    ]  # two retries
    headers = {"Authorization": f"Bearer {key}", "Content-Type": "application/json"}
    with ServerThread(settings) as url, httpx.Client(base_url=url, headers=headers, timeout=60) as client:
        with ThreadPoolExecutor(8) as pool:
            codes = list(pool.map(lambda b: client.post("/api/v1/tests", content=b).status_code, bodies))
        assert sorted(codes) == [200] * 2 + [201] * 18, "each record stored once; the retries get 200"
        for n in range(3):
            a = client.get(f"/api/v1/actuators/EMA-C{n}").json()
            assert a["tests_count"] == 6
            assert a["status"] == "ok" and a["baseline"]["state"] == "active"
            tests = client.get(f"/api/v1/actuators/EMA-C{n}/tests").json()
            assert tests["count"] == 6
            assert len({t["test_uid"] for t in tests["data"]}) == 6

"""16 concurrent uploads that all cross one actuator's alarm threshold raise exactly one alarm."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

from actuator.model.params import REFERENCE
from backend.auth import create_key
from backend.config import Settings
from backend.server_thread import ServerThread
from db.migrate import upgrade
from db.session import make_engine, make_sessionmaker
from tests.api.conftest import make_record


def test_concurrent_uploads_crossing_the_threshold_raise_one_alarm(db_url: str, tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, database_url=db_url, analysis_workers=2)
    engine = make_engine(db_url)
    upgrade(engine)
    with make_sessionmaker(engine)() as session:
        key = create_key(session, "gateway")
        session.commit()
    engine.dispose()
    headers = {"Authorization": f"Bearer {key}", "Content-Type": "application/json"}
    worn = REFERENCE.scaled(D=1.3)
    with ServerThread(settings) as url, httpx.Client(base_url=url, headers=headers, timeout=120) as client:
        for seed in range(5):
            assert client.post("/api/v1/tests", content=json.dumps(make_record(seed))).status_code == 201
        bodies = [json.dumps(make_record(100 + k, params=worn)) for k in range(16)]
        with ThreadPoolExecutor(16) as pool:
            codes = list(pool.map(lambda b: client.post("/api/v1/tests", content=b).status_code, bodies))
        assert codes == [201] * 16
        alarms = client.get("/api/v1/alarms", params={"actuator_id": "EMA-0001"}).json()
        assert alarms["count"] == 1, alarms
        assert alarms["data"][0]["cause"] == "friction" and alarms["data"][0]["severity"] == "alarm"
        assert client.get("/api/v1/actuators/EMA-0001").json()["open_alarms"] == 1

"""Trend images under load: no session held while drawing, a cache, a bounded queue."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import pytest

import backend.trend_images
from backend.auth import create_key
from backend.config import Settings
from backend.server_thread import ServerThread
from db.migrate import upgrade
from db.session import make_engine, make_sessionmaker
from tests.api.conftest import CONSTANTS, Api, make_record

render_trend = backend.trend_images.render_trend


class SlowRender:
    """render_trend, counted, each call taking a while so that requests overlap."""

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s
        self.calls = 0
        self.lock = threading.Lock()

    def __call__(self, data: Any, fmt: str) -> bytes:
        with self.lock:
            self.calls += 1
        time.sleep(self.delay_s)  # a stand-in for a big figure's CPU time
        return render_trend(data, fmt)


def _server(db_url: str, tmp_path: Path, **changes: Any) -> tuple[Settings, str]:
    engine = make_engine(db_url)
    upgrade(engine)
    with make_sessionmaker(engine)() as session:
        key = create_key(session, "admin")
        session.commit()
    engine.dispose()
    settings = Settings(
        data_dir=tmp_path, database_url=db_url, analysis_workers=0, webhook_process=False, **changes
    )
    return settings, key


def test_parallel_trend_images_leave_the_pool_to_others(
    db_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    slow = SlowRender(0.3)
    monkeypatch.setattr(backend.trend_images, "render_trend", slow)
    settings, key = _server(db_url, tmp_path, db_pool_size=2, db_max_overflow=0, db_pool_timeout_s=5.0)
    headers = {"Authorization": f"Bearer {key}"}
    ids = [f"EMA-T{n}" for n in range(6)]
    with ServerThread(settings) as url, httpx.Client(base_url=url, headers=headers, timeout=120) as client:
        for aid in ids:
            assert client.post(
                "/api/v1/actuators", json={"actuator_id": aid, "constants": CONSTANTS}
            ).is_success
        paths = [f"/api/v1/actuators/{ids[n % 6]}/trend.png" for n in range(24)]
        with ThreadPoolExecutor(24) as pool:
            images = [pool.submit(client.get, p) for p in paths]
            summaries = [pool.submit(client.get, "/api/v1/fleet/summary") for _ in range(8)]
            trend = [f.result() for f in images]
            fleet = [f.result() for f in summaries]
        assert [r.status_code for r in fleet] == [200] * 8, "other clients are served meanwhile"
        assert [r.status_code for r in trend] == [200] * 24
        assert all(r.content.startswith(b"\x89PNG") for r in trend)
        assert slow.calls == 6, "one render per actuator: the others joined it or hit the cache"
        again = client.get(f"/api/v1/actuators/{ids[0]}/trend.png")
        assert again.content == trend[0].content and slow.calls == 6, "cached: no new render"
        svg = client.get(f"/api/v1/actuators/{ids[0]}/trend.svg")
        assert svg.status_code == 200 and slow.calls == 7, "another format is another image"


def test_a_new_test_makes_a_new_image_and_a_full_queue_is_503(
    api: Api, monkeypatch: pytest.MonkeyPatch
) -> None:
    counted = SlowRender(0.0)
    monkeypatch.setattr(backend.trend_images, "render_trend", counted)
    path = "/api/v1/actuators/EMA-0001/trend.svg"
    assert api.upload(make_record(1)).status_code == 201
    first = api.get(path)
    assert api.get(path).content == first.content and counted.calls == 1
    assert api.upload(make_record(2)).status_code == 201
    assert api.get(path).status_code == 200 and counted.calls == 2, "a new test: drawn again"
    assert api.get("/api/v1/actuators/NOPE/trend.svg").status_code == 404
    images = api.client.app.state.trend_images  # type: ignore[attr-defined]
    images.max_waiting = 0  # as if that many different renders were waiting
    r = api.get("/api/v1/actuators/EMA-0001/trend.png")
    assert r.status_code == 503 and r.headers["retry-after"] == "2"
    assert api.get(path).status_code == 200, "a cached image is served even then"

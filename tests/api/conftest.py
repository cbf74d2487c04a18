"""Fixtures for the API tests: every test runs on SQLite and on the local PostgreSQL.

PostgreSQL: one scratch database per test session (created in the server's ``test`` database's
cluster, migrated once, dropped at the end); tables are emptied before each test. SQLite: a new
file per test. The application is the real one (`backend.app.create_app`), driven over HTTP by
httpx through Starlette's test client; analysis runs in threads so the tests stay fast.
"""

from __future__ import annotations

import json
import uuid
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from typing import Any

import psycopg
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text

from actuator.identification.perturbation import run_test
from actuator.identification.records import record_from_trajectory
from actuator.model.params import REFERENCE, PhysicalParams
from backend.app import create_app
from backend.auth import create_key
from backend.config import Settings
from db.migrate import upgrade
from db.models import Base
from db.session import make_engine

PG_ADMIN = "postgresql://postgres@127.0.0.1:5432/test"


@pytest.fixture(scope="session")
def pg_url() -> Iterator[str]:
    """A scratch PostgreSQL database, migrated to head."""
    name = f"ema_test_{uuid.uuid4().hex[:10]}"
    with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    url = f"postgresql://postgres@127.0.0.1:5432/{name}"
    engine = make_engine(url)
    upgrade(engine)
    engine.dispose()
    yield url
    with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'ema.db'}"
    url: str = request.getfixturevalue("pg_url")
    truncate_all(url)
    return url


def truncate_all(url: str) -> None:
    """Empty every table of the PostgreSQL database at ``url`` (ids restart at 1)."""
    engine = make_engine(url)
    with engine.begin() as conn:
        tables = ", ".join(f'"{t.name}"' for t in Base.metadata.sorted_tables)
        conn.execute(text(f"TRUNCATE {tables} RESTART IDENTITY CASCADE"))
    engine.dispose()


@pytest.fixture
def settings(db_url: str, tmp_path: Path) -> Settings:
    # the workers in the server's process (threads, a task): an app per test starts no processes
    return Settings(data_dir=tmp_path, database_url=db_url, analysis_workers=0, webhook_process=False)


class Api:
    """A test client with one key per role."""

    def __init__(self, client: TestClient, keys: dict[str, str]) -> None:
        self.client = client
        self.keys = keys

    def h(self, role: str | None) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.keys[role]}"} if role else {}

    def get(self, path: str, role: str | None = "viewer", **kw: Any) -> Any:
        return self.client.get(path, headers=self.h(role), **kw)

    def post(self, path: str, body: Any = None, role: str | None = "maintainer", **kw: Any) -> Any:
        return self.client.post(path, json=body, headers=self.h(role), **kw)

    def upload(self, record: dict[str, Any], role: str | None = "gateway") -> Any:
        headers = {**self.h(role), "Content-Type": "application/json"}
        return self.client.post("/api/v1/tests", content=json.dumps(record), headers=headers)


@contextmanager
def running_api(settings: Settings) -> Iterator[Api]:
    """The application with these settings, and one key per role."""
    app = create_app(settings)
    with TestClient(app) as client:
        with app.state.sessions() as session:
            keys = {role: create_key(session, role) for role in ("viewer", "maintainer", "gateway", "admin")}
            session.commit()
        yield Api(client, keys)


@pytest.fixture
def api(settings: Settings) -> Iterator[Api]:
    with running_api(settings) as running:
        yield running


@pytest.fixture
def api_with(settings: Settings) -> Callable[..., AbstractContextManager[Api]]:
    """``with api_with(retention_last_n=2) as api:``: the application with changed settings."""

    def start(**changes: Any) -> AbstractContextManager[Api]:
        return running_api(settings.model_copy(update=changes))

    return start


def make_record(
    seed: int,
    actuator_id: str = "EMA-0001",
    params: PhysicalParams = REFERENCE,
    started_at: str | None = None,
) -> dict[str, Any]:
    """An ema.test/1 record of a simulated 4 s test (distinct uid per seed and plant)."""
    from datetime import UTC, datetime, timedelta

    when = datetime(2026, 1, 1, tzinfo=UTC) + timedelta(days=seed)
    rec = record_from_trajectory(
        run_test(params, seed=seed), 1000.0, actuator_id=actuator_id, started_at=when
    )
    if started_at is not None:
        rec["started_at"] = started_at
    return rec


ApiWith = Callable[..., AbstractContextManager[Api]]

CONSTANTS = {"amplifier_gain": 1.0, "gear_ratio": 10.0, "screw_lead_m": 0.005}


def make_current_record(
    seed: int,
    actuator_id: str = "EMA-0001",
    params: PhysicalParams = REFERENCE,
    *,
    rate_hz: float = 500.0,
    duration_s: float = 2.0,
) -> dict[str, Any]:
    """An ema.test/1 record of a simulated current-driven test (a CiA 402 drive in cyclic
    synchronous torque): band-limited noise (1 A RMS, 10 Hz, zero mean) on the current demand
    of the simulated drive (its 500 Hz PI current loop), the reference sensor noise, Kt known
    as the drive's rated value (the true Kt here). Same day per seed as `make_record`."""
    from datetime import UTC, datetime, timedelta

    from actuator.identification.signals import band_limited_noise
    from actuator.model.drive import Drive
    from actuator.model.simulate import SensorNoise

    n = int(rate_hz * duration_s)
    demand = band_limited_noise(n, rate_hz, 10.0, 1.0, seed)
    drive = Drive(params, rate_hz=rate_hz, noise=SensorNoise(), seed=seed)
    i, w, x = [], [], []
    for k in range(n):
        r = drive.read()  # measured before the sample's demand acts, as the drive's TPDO
        i.append(r.i)
        w.append(r.w)
        x.append(r.x)
        drive.step(float(demand[k]))
    when = datetime(2026, 1, 1, tzinfo=UTC) + timedelta(days=seed)
    return {
        "schema": "ema.test/1",
        "test_uid": str(uuid.uuid5(uuid.NAMESPACE_URL, f"cst/{actuator_id}/{seed}/{params}")),
        "actuator_id": actuator_id,
        "started_at": when.isoformat().replace("+00:00", "Z"),
        "sample_rate_hz": rate_hz,
        "input": "current",
        "constants": dict(CONSTANTS),
        "known": {"Kt": params.Kt},
        "signals": {"i_demand": demand.tolist(), "i": i, "w": w, "x": x},
    }

"""Races over real HTTP: of parallel state changes of one row exactly one wins, the rest get 409.

A uvicorn server on loopback runs the sync routes in its thread pool, each request with its own
session; 16 client threads fire at once (a barrier), on SQLite and on PostgreSQL.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from backend.auth import create_key
from backend.config import Settings
from backend.server_thread import ServerThread
from db.migrate import upgrade
from db.models import Actuator, Alarm, AlarmEvent, AuditEntry, TestRequest
from db.session import make_engine, make_sessionmaker
from tests.api.conftest import CONSTANTS

N = 16


@dataclass
class Live:
    url: str
    keys: dict[str, str]
    sessions: sessionmaker[Session]
    actuator_pk: int


@pytest.fixture
def live(db_url: str, tmp_path: Path) -> Iterator[Live]:
    engine = make_engine(db_url)
    upgrade(engine)
    sessions = make_sessionmaker(engine)
    with sessions() as session:
        keys = {role: create_key(session, role) for role in ("maintainer", "gateway")}
        a = Actuator(actuator_id="EMA-RACE", **CONSTANTS)
        session.add(a)
        session.commit()
        pk = a.id
    settings = Settings(data_dir=tmp_path, database_url=db_url, analysis_workers=0)
    with ServerThread(settings) as url:
        yield Live(url, keys, sessions, pk)
    engine.dispose()


def _fire(live: Live, role: str, path: str, bodies: list[dict[str, Any]]) -> list[int]:
    """POST every body at once from its own thread and connection; the status codes."""
    barrier = threading.Barrier(len(bodies))
    headers = {"Authorization": f"Bearer {live.keys[role]}"}

    def one(body: dict[str, Any]) -> int:
        with httpx.Client(base_url=live.url, headers=headers, timeout=60) as client:
            barrier.wait()
            return client.post(path, json=body).status_code

    with ThreadPoolExecutor(len(bodies)) as pool:
        return list(pool.map(one, bodies))


@pytest.mark.parametrize("state", ["active_unacknowledged", "cleared_unacknowledged"])
def test_parallel_acknowledgements_one_wins(live: Live, state: str) -> None:
    with live.sessions() as session:
        alarm = Alarm(actuator_pk=live.actuator_pk, cause="friction", severity="alarm", state=state)
        session.add(alarm)
        session.commit()
        alarm_id = alarm.id
    bodies = [{"comment": f"ack {n}"} for n in range(N)]
    codes = _fire(live, "maintainer", f"/api/v1/alarms/{alarm_id}/ack", bodies)
    assert sorted(codes) == [200] + [409] * (N - 1)
    with live.sessions() as session:
        alarm = session.get_one(Alarm, alarm_id)
        assert alarm.state == ("active_acknowledged" if state.startswith("active") else "cleared")
        events = session.scalars(select(AlarmEvent).where(AlarmEvent.alarm_pk == alarm_id)).all()
        assert [e.kind for e in events] == ["acknowledged"]
        assert events[0].detail["comment"] == alarm.comment
        audits = session.scalars(select(AuditEntry).where(AuditEntry.action == "alarm.ack")).all()
        assert [a.detail["comment"] for a in audits] == [alarm.comment]


def test_parallel_completions_one_wins(live: Live) -> None:
    with live.sessions() as session:
        r = TestRequest(actuator_pk=live.actuator_pk, state="running", requested_by="m", claimed_by="g")
        session.add(r)
        session.commit()
        rid = r.id
    bodies = [{"ok": False, "detail": f"attempt {n}"} for n in range(N)]
    codes = _fire(live, "gateway", f"/api/v1/test-requests/{rid}/complete", bodies)
    assert sorted(codes) == [200] + [409] * (N - 1)
    with live.sessions() as session:
        r = session.get_one(TestRequest, rid)
        assert r.state == "failed"
        audits = session.scalars(select(AuditEntry).where(AuditEntry.action == "test_request.complete")).all()
        assert len(audits) == 1 and audits[0].detail["request_id"] == rid
        n_requests = session.scalar(select(func.count()).select_from(TestRequest))
        assert n_requests == 1


def test_parallel_claims_one_wins(live: Live) -> None:
    with live.sessions() as session:
        r = TestRequest(actuator_pk=live.actuator_pk, state="pending", requested_by="m")
        session.add(r)
        session.commit()
        rid = r.id
    codes = _fire(live, "gateway", f"/api/v1/test-requests/{rid}/claim", [{}] * N)
    assert sorted(codes) == [200] + [409] * (N - 1)

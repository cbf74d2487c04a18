"""Migrations 0010 and 0011 on a database with data: upgrade and downgrade keep every row.

Oracle: the row counts of each table before and after, and the values the new columns must take
for existing rows (``kind`` ``test``, ``input`` ``voltage``). Each test has a database of its own
(SQLite file, or a scratch PostgreSQL database), since it moves it between revisions.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import psycopg
import pytest
import sqlalchemy as sa
from alembic import command
from sqlalchemy import Engine, MetaData, Table, insert, text

from db.migrate import alembic_config, upgrade
from db.session import make_engine
from tests.api.conftest import PG_ADMIN

TABLES = ("actuators", "tests", "reanalyses", "test_requests")


@pytest.fixture(params=["sqlite", "postgresql"])
def engine(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Engine]:
    if request.param == "sqlite":
        e = make_engine(f"sqlite:///{tmp_path / 'ema.db'}")
        yield e
        e.dispose()
        return
    name = f"ema_mig_{uuid.uuid4().hex[:10]}"
    with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    e = make_engine(f"postgresql://postgres@127.0.0.1:5432/{name}")
    yield e
    e.dispose()
    with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def _dummy(col: sa.Column[Any]) -> Any:
    kinds: list[tuple[type, Any]] = [
        (sa.Boolean, True),
        (sa.Integer, 1),
        (sa.Float, 1.0),
        (sa.DateTime, datetime(2026, 1, 1, tzinfo=UTC)),
        (sa.JSON, {}),
        (sa.LargeBinary, b""),
    ]
    return next((v for t, v in kinds if isinstance(col.type, t)), "x")


def _add(conn: sa.Connection, name: str, **values: Any) -> int:
    """A row with ``values`` and a placeholder in every other required column."""
    t = Table(name, MetaData(), autoload_with=conn)
    row = dict(values)
    for c in t.columns:
        if c.name not in row and not c.nullable and not c.primary_key and c.server_default is None:
            row[c.name] = _dummy(c)
    return int(conn.execute(insert(t).values(**row).returning(t.c.id)).scalar_one())


def _counts(engine: Engine) -> dict[str, int]:
    with engine.connect() as conn:
        return {t: int(conn.execute(text(f"SELECT count(*) FROM {t}")).scalar_one()) for t in TABLES}


def _downgrade(engine: Engine, revision: str) -> None:
    cfg = alembic_config(engine.url.render_as_string(hide_password=False))
    with engine.begin() as conn:  # as the service connects: SQLite with its foreign keys on
        cfg.attributes["connection"] = conn
        command.downgrade(cfg, revision)


def test_0010_and_0011_upgrade_and_downgrade_keep_the_rows(engine: Engine) -> None:
    upgrade(engine, "0009")
    with engine.begin() as conn:
        a = _add(conn, "actuators", actuator_id="EMA-0001")
        t = _add(conn, "tests", actuator_pk=a, test_uid=str(uuid.uuid4()), p_R=1.0)
        _add(conn, "reanalyses", test_pk=t, analysis_version="2")
        _add(conn, "test_requests", actuator_pk=a, state="pending")
    before = _counts(engine)
    assert before == dict.fromkeys(TABLES, 1)
    upgrade(engine)
    assert _counts(engine) == before
    with engine.connect() as conn:
        assert conn.execute(text("SELECT kind FROM test_requests")).scalars().all() == ["test"]
        assert conn.execute(text("SELECT input, extra FROM tests")).all() == [("voltage", None)]
    _downgrade(engine, "0009")
    assert _counts(engine) == before  # the re-analyses of the tests are still there
    upgrade(engine)
    assert _counts(engine) == before


def test_0011_downgrade_refuses_while_current_driven_tests_are_stored(engine: Engine) -> None:
    # revision 0010 reads every accepted test's six parameters: a row without R, L, Ke breaks it
    upgrade(engine)
    with engine.begin() as conn:
        a = _add(conn, "actuators", actuator_id="EMA-0001")
        _add(conn, "tests", actuator_pk=a, test_uid=str(uuid.uuid4()), input="current", p_D=1e-4)
    with pytest.raises(RuntimeError, match=r"1 current-driven test\(s\) are stored"):
        _downgrade(engine, "0010")
    with engine.connect() as conn:  # nothing changed
        assert conn.execute(text("SELECT input FROM tests")).scalars().all() == ["current"]
    with engine.begin() as conn:
        conn.execute(text("DELETE FROM tests WHERE input = 'current'"))
    _downgrade(engine, "0010")
    assert _counts(engine)["actuators"] == 1


def test_downgrades_to_0006_keep_the_actuators_and_their_alarms(engine: Engine) -> None:
    # 0008 and 0007 drop columns of actuators and alarms: a batch copy of those tables deleted,
    # on SQLite with its foreign keys on, every test, baseline and alarm (event) with them
    upgrade(engine)
    with engine.begin() as conn:
        a = _add(conn, "actuators", actuator_id="EMA-0001")
        _add(conn, "tests", actuator_pk=a, test_uid=str(uuid.uuid4()), p_R=1.0)
        _add(conn, "baselines", actuator_pk=a)
        alarm = _add(conn, "alarms", actuator_pk=a)
        _add(conn, "alarm_events", alarm_pk=alarm)
    tables = ("actuators", "tests", "baselines", "alarms", "alarm_events")
    with engine.connect() as conn:
        before = {t: conn.execute(text(f"SELECT count(*) FROM {t}")).scalar_one() for t in tables}
    assert before == dict.fromkeys(tables, 1)
    _downgrade(engine, "0006")
    with engine.connect() as conn:
        assert {t: conn.execute(text(f"SELECT count(*) FROM {t}")).scalar_one() for t in tables} == before
    upgrade(engine)

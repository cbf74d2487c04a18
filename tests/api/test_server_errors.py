"""Server faults: one short log record for a 500, 503 with Retry-After while the database is down."""

from __future__ import annotations

import logging
from typing import Any

import pytest
from fastapi import FastAPI, Request
from fastapi.testclient import TestClient
from sqlalchemy import text
from sqlalchemy.exc import OperationalError

from backend.app import create_app
from backend.config import Settings
from backend.errors import DB_RETRY_AFTER_S


def _with_route(app: FastAPI, path: str, endpoint: Any) -> None:
    app.add_api_route(path, endpoint, methods=["GET"])
    app.router.routes.insert(0, app.router.routes.pop())  # before the dashboard's mount at "/"


def test_a_500_is_logged_once_without_its_sql_parameters(
    settings: Settings, caplog: pytest.LogCaptureFixture
) -> None:
    app = create_app(settings)
    secret = "P" * 140_000

    def boom(request: Request) -> None:
        with request.app.state.sessions() as session:
            session.execute(text("SELECT * FROM no_such_table WHERE a = :p"), {"p": secret})

    _with_route(app, "/boom", boom)
    with TestClient(app, raise_server_exceptions=True) as client, caplog.at_level(logging.INFO):
        caplog.clear()
        r = client.get("/boom")  # raise_server_exceptions: an error re-raised to the server fails here
    assert r.status_code == 500
    assert r.headers["content-type"].startswith("application/problem+json")
    assert "no_such_table" not in r.text, "no internals to the client"
    errors = [rec for rec in caplog.records if rec.levelno >= logging.ERROR]
    assert len(errors) == 1
    logged = errors[0].getMessage()
    assert "no_such_table" in logged and "/boom" in logged
    assert "PPPP" not in logged and len(logged) < 10_000


def test_an_unreachable_database_is_503_with_retry_after(settings: Settings) -> None:
    app = create_app(settings)

    def down() -> Any:
        raise OperationalError("SELECT 1", {}, ConnectionRefusedError("connection refused"))

    with TestClient(app) as client:
        app.state.sessions = down
        r = client.get("/api/v1/actuators", headers={"Authorization": "Bearer ema_vi_whatever"})
        assert r.status_code == 503
        assert r.headers["retry-after"] == str(DB_RETRY_AFTER_S)
        assert "retry" in r.json()["detail"]
        r = client.post(
            "/api/v1/tests",
            content=b"{}",
            headers={"Authorization": "Bearer x", "Content-Type": "application/json"},
        )
        assert r.status_code == 503

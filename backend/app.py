"""The FastAPI application: REST API v1, migrations at start, the analysis pool."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from backend.analysis_service import AnalysisPool
from backend.api.deps import CurrentReader
from backend.api.routes import actuators, alarms, fleet, loop_tests, test_requests, tests, webhooks
from backend.config import Settings, get_settings
from backend.errors import PROBLEM, install_handlers, problem_response
from backend.metrics import CONTENT_TYPE_LATEST, Metrics
from backend.retention import purge_all
from backend.webhooks.worker import start_worker
from db.migrate import upgrade
from db.session import make_engine, make_sessionmaker

__all__ = ["create_app"]

log = logging.getLogger("ema.backend")

FRONTEND = Path(__file__).resolve().parents[1] / "frontend" / "dist"

DESCRIPTION = """
Condition monitoring of electro-mechanical actuators: upload perturbation tests (`ema.test/1`),
read each actuator's six physical parameters, baseline, trend and health, and manage alarms.

Every write needs `Authorization: Bearer <key>` with a role that may do it (viewer, maintainer,
gateway, admin); reads need a key unless the server runs with `EMA_PUBLIC_READ=1`. Errors are
RFC 9457 problem details (`application/problem+json`).
"""


class BodyLimit:
    """Refuse request bodies over a size with 413, by Content-Length or while streaming."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = dict(scope.get("headers", [])).get(b"content-length")
        if length is not None and length.isdigit() and int(length) > self.max_bytes:
            await self._too_large(scope, receive, send)
            return
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    raise _TooLargeError
            return message

        try:
            await self.app(scope, limited, send)
        except _TooLargeError:
            await self._too_large(scope, receive, send)

    async def _too_large(self, scope: Scope, receive: Receive, send: Send) -> None:
        response = problem_response(
            413, f"the request body exceeds {self.max_bytes} bytes (EMA_MAX_BODY_BYTES)"
        )
        await response(scope, receive, send)


class _TooLargeError(Exception):
    pass


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the application; the database is migrated and the workers start in the lifespan."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        engine = make_engine(settings.url)
        await asyncio.to_thread(upgrade, engine)
        app.state.engine = engine
        app.state.sessions = make_sessionmaker(engine)
        app.state.metrics = Metrics(app.state.sessions)
        app.state.pool = AnalysisPool(settings.analysis_workers)
        app.state.locks = {}
        await app.state.pool.start()
        with app.state.sessions() as session:
            purged = purge_all(session, settings)
            session.commit()
        if purged:
            log.info("retention: dropped the raw signals of %d tests", purged)
        stop_webhooks = start_worker(app.state.sessions, settings)
        try:
            yield
        finally:
            await stop_webhooks()
            app.state.pool.close()
            engine.dispose()

    app = FastAPI(
        title="EMA fleet health",
        version="1.0.0",
        description=DESCRIPTION,
        lifespan=lifespan,
        generate_unique_id_function=lambda route: (
            f"{route.tags[0]}-{route.name}" if route.tags else route.name
        ),
    )
    app.state.settings = settings
    install_handlers(app)
    common: dict[int | str, dict[str, Any]] = {
        401: {**PROBLEM, "description": "no key, or an unknown one"},
        403: {**PROBLEM, "description": "the key's role may not do this"},
        422: {**PROBLEM, "description": "invalid parameters: which one and why"},
        500: {**PROBLEM, "description": "a server fault (logged); nothing was half-written"},
    }
    for module in (actuators, tests, alarms, fleet, test_requests, loop_tests, webhooks):
        app.include_router(module.router, prefix="/api/v1", responses=common)

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            spec = get_openapi(
                title=app.title, version=app.version, description=app.description, routes=app.routes
            )
            spec.setdefault("components", {}).setdefault("schemas", {}).update(tests.RECORD_DEFS)
            app.openapi_schema = spec
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]

    @app.get("/metrics", include_in_schema=False)
    def metrics(_: CurrentReader) -> Response:
        """Prometheus text format (see backend.metrics); a reader's key, as every read."""
        return Response(app.state.metrics.render(), media_type=CONTENT_TYPE_LATEST)

    @app.get("/healthz", include_in_schema=False)
    def healthz() -> JSONResponse:
        return JSONResponse({"status": "ok"})

    if FRONTEND.is_dir():
        app.mount("/", StaticFiles(directory=FRONTEND, html=True), name="frontend")
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    return app

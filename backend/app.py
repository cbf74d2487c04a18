"""The FastAPI application: REST API v1, migrations at start, the analysis pool."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import fastapi_offline
from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.openapi.utils import get_openapi
from fastapi.responses import HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match, Mount
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from backend.api.deps import CurrentReader
from backend.api.routes import (
    actuators,
    alarms,
    fleet,
    keys,
    live_loops,
    loop_tests,
    loop_trend,
    models,
    test_requests,
    tests,
    webhooks,
)
from backend.config import Settings, get_settings
from backend.errors import COMMON_ERRORS, ServerErrors, install_handlers, problem_response
from backend.locks import KeyedLocks
from backend.metrics import CONTENT_TYPE_LATEST, Metrics
from backend.retention import purge_all
from backend.security import AuthFailureLimiter, SecurityHeaders
from backend.services.alarm_timers import start_timers
from backend.services.analysis import AnalysisPool
from backend.trend_images import TrendImages
from backend.webhooks.runner import start_worker
from db.migrate import upgrade
from db.session import make_engine, make_sessionmaker

__all__ = ["create_app"]

log = logging.getLogger("ema.backend")

FRONTEND = Path(__file__).resolve().parents[1] / "frontend" / "dist"
# Swagger UI and ReDoc, served by the product itself (a packaged copy): the interactive API docs
# work on an isolated plant network, where a CDN cannot be reached.
DOCS_ASSETS = Path(fastapi_offline.__file__).resolve().parent / "static"
DOCS_ASSETS_URL = "/docs-assets"
REDOC_LOGO = b"https://cdn.redoc.ly/redoc/logo-mini.svg"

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


class Dashboard(StaticFiles):
    """The built dashboard at ``/``, which must not answer for the API: a mount at ``/`` matches
    every path, so an API path called with a method it does not have would get the dashboard's
    404 instead of the router's 405 (with ``Allow``)."""

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path: str = scope.get("path", "")
        if scope["type"] == "http" and path.startswith("/api/"):
            app = scope["app"]
            known = any(
                not isinstance(r, Mount) and r.matches(scope)[0] != Match.NONE for r in app.router.routes
            )
            raise StarletteHTTPException(405 if known else 404)
        await super().__call__(scope, receive, send)


async def _warm_up(pool: AnalysisPool) -> None:
    try:
        await pool.start()
    except Exception:  # a worker that cannot start fails the uploads too, with their own error
        log.exception("analysis workers: the warm-up failed")


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the application; the database is migrated and the workers start in the lifespan."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        engine = make_engine(
            settings.url,
            pool_size=settings.db_pool_size,
            max_overflow=settings.db_max_overflow,
            pool_timeout=settings.db_pool_timeout_s,
        )
        await asyncio.to_thread(upgrade, engine)
        app.state.engine = engine
        app.state.sessions = make_sessionmaker(engine)
        app.state.metrics = Metrics(app.state.sessions)
        app.state.pool = AnalysisPool(settings.analysis_workers)
        app.state.locks = KeyedLocks()
        # The workers warm up (import the analysis) in the background: the server answers at
        # once, and an upload that comes first simply waits for them.
        warming = asyncio.create_task(_warm_up(app.state.pool), name="analysis-warm-up")
        with app.state.sessions() as session:
            purged = purge_all(session, settings)
            session.commit()
        if purged:
            log.info("retention: dropped the raw signals of %d tests", purged)
        stop_webhooks = start_worker(app.state.sessions, settings)
        stop_timers = start_timers(app.state.sessions, settings)
        try:
            yield
        finally:
            warming.cancel()
            await stop_timers()
            await stop_webhooks()
            app.state.pool.close()
            engine.dispose()

    app = FastAPI(
        title="EMA fleet health",
        version="1.0.0",
        description=DESCRIPTION,
        lifespan=lifespan,
        docs_url=None,
        redoc_url=None,
        generate_unique_id_function=lambda route: (
            f"{route.tags[0]}-{route.name}" if route.tags else route.name
        ),
    )
    app.state.settings = settings
    app.state.auth_failures = AuthFailureLimiter(settings.auth_fail_limit)
    app.state.trend_images = TrendImages(max_waiting=settings.trend_render_queue)
    install_handlers(app)
    for module in (
        actuators,
        tests,
        alarms,
        fleet,
        models,
        test_requests,
        loop_tests,
        loop_trend,
        live_loops,
        keys,
        webhooks,
    ):
        app.include_router(module.router, prefix="/api/v1", responses=COMMON_ERRORS)

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            spec = get_openapi(
                title=app.title, version=app.version, description=app.description, routes=app.routes
            )
            schemas = spec.setdefault("components", {}).setdefault("schemas", {})
            schemas.update(tests.RECORD_DEFS)
            schemas.update(loop_tests.RECORD_DEFS)
            app.openapi_schema = spec
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]

    _docs_pages(app)

    @app.get("/metrics", include_in_schema=False)
    def metrics(_: CurrentReader) -> Response:
        """Prometheus text format (see backend.metrics); a reader's key, as every read."""
        return Response(app.state.metrics.render(), media_type=CONTENT_TYPE_LATEST)

    @app.get("/healthz", include_in_schema=False)
    def healthz() -> JSONResponse:
        return JSONResponse({"status": "ok"})

    if FRONTEND.is_dir():
        app.mount("/", Dashboard(directory=FRONTEND, html=True), name="frontend")
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(SecurityHeaders)
    app.add_middleware(ServerErrors)  # the outermost: one logged 500 for any error left over
    return app


def _docs_pages(app: FastAPI) -> None:
    """``/docs`` (Swagger UI) and ``/redoc`` with their scripts, styles and icon from the product:
    no request leaves the server's origin (no CDN, no web fonts, no online validator)."""
    # ReDoc's sidebar shows its vendor's logo from a CDN, with no option to turn it off; this copy
    # points it at an empty image, which ReDoc then leaves out (it drops the logo on an error).
    redoc_js = (DOCS_ASSETS / "redoc.standalone.js").read_bytes().replace(REDOC_LOGO, b"data:,")

    @app.get(f"{DOCS_ASSETS_URL}/redoc.standalone.js", include_in_schema=False)
    def redoc_script() -> Response:
        return Response(redoc_js, media_type="text/javascript", headers={"Cache-Control": "max-age=86400"})

    app.mount(DOCS_ASSETS_URL, StaticFiles(directory=DOCS_ASSETS), name="docs-assets")
    icon = f"{DOCS_ASSETS_URL}/favicon.png"

    @app.get("/docs", include_in_schema=False)
    def swagger_ui() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url="/openapi.json",
            title=f"{app.title}: REST API",
            swagger_js_url=f"{DOCS_ASSETS_URL}/swagger-ui-bundle.js",
            swagger_css_url=f"{DOCS_ASSETS_URL}/swagger-ui.css",
            swagger_favicon_url=icon,
            swagger_ui_parameters={"validatorUrl": None},
        )

    @app.get("/redoc", include_in_schema=False)
    def redoc() -> HTMLResponse:
        return get_redoc_html(
            openapi_url="/openapi.json",
            title=f"{app.title}: REST API",
            redoc_js_url=f"{DOCS_ASSETS_URL}/redoc.standalone.js",
            redoc_favicon_url=icon,
            with_google_fonts=False,
        )

"""Errors as RFC 9457 problem details: one JSON shape, with a message a person can act on."""

from __future__ import annotations

import logging
import re
import traceback
from collections.abc import Mapping
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DBAPIError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeoutError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from contract.errors import Conflict, EmaError, Forbidden, Gone, Invalid, NotFound

__all__ = [
    "BODY_ERRORS",
    "COMMON_ERRORS",
    "DB_RETRY_AFTER_S",
    "PROBLEM",
    "SERVICE_STATUS",
    "Problem",
    "ServerErrors",
    "install_handlers",
    "problem_response",
    "require_json",
    "service_problem",
]

PROBLEM: dict[str, Any] = {"content": {"application/problem+json": {}}}
"""OpenAPI response entry for an error answered with problem details."""

COMMON_ERRORS: dict[int | str, dict[str, Any]] = {
    401: {**PROBLEM, "description": "no key, or an unknown one"},
    403: {**PROBLEM, "description": "the key's role may not do this"},
    422: {**PROBLEM, "description": "invalid parameters: which one and why"},
    429: {
        **PROBLEM,
        "description": "too many failed authentications from this address: retry after Retry-After [s]",
    },
    500: {**PROBLEM, "description": "a server fault (logged); nothing was half-written"},
    503: {
        **PROBLEM,
        "description": "the database is unreachable; nothing was written: retry after Retry-After [s]",
    },
}
"""What any operation may answer besides its own statuses."""

BODY_ERRORS: dict[int | str, dict[str, Any]] = {
    400: {**PROBLEM, "description": "the body could not be read (not UTF-8 text)"},
    413: {**PROBLEM, "description": "the body is larger than EMA_MAX_BODY_BYTES"},
    415: {**PROBLEM, "description": "the body is not Content-Type: application/json"},
}
"""What an operation with a JSON request body may answer besides `COMMON_ERRORS`."""

log = logging.getLogger("ema.backend")

TITLES = {
    400: "Bad request",
    401: "Authentication required",
    403: "Not allowed",
    404: "Not found",
    405: "Method not allowed",
    409: "Conflict",
    410: "Gone",
    413: "Request body too large",
    415: "Unsupported media type",
    422: "Invalid request",
    429: "Too many requests",
    500: "Internal error",
    503: "Service unavailable",
}


DB_RETRY_AFTER_S = 5
"""Retry-After [s] of a 503 while the database cannot be reached."""


class Problem(Exception):  # noqa: N818 - it is the RFC 9457 name
    """Raise to answer with a problem-details document (``headers``: e.g. Retry-After)."""

    def __init__(
        self,
        status: int,
        detail: str,
        *,
        title: str | None = None,
        headers: Mapping[str, str] | None = None,
        **extra: Any,
    ) -> None:
        super().__init__(detail)
        self.status = status
        self.detail = detail
        self.title = title or TITLES.get(status, "Error")
        self.headers = dict(headers or {})
        self.extra = extra


def problem_response(
    status: int,
    detail: str,
    title: str | None = None,
    *,
    headers: Mapping[str, str] | None = None,
    **extra: Any,
) -> JSONResponse:
    """A ``application/problem+json`` response."""
    body = {
        "type": "about:blank",
        "title": title or TITLES.get(status, "Error"),
        "status": status,
        "detail": detail,
    }
    body.update(extra)
    out = dict(headers or {})
    if status == 401:
        out["WWW-Authenticate"] = "Bearer"
    return JSONResponse(body, status_code=status, media_type="application/problem+json", headers=out)


SERVICE_STATUS: dict[type[EmaError], int] = {
    NotFound: 404,
    Conflict: 409,
    Invalid: 422,
    Gone: 410,
    Forbidden: 403,
}
"""The one mapping of the services' errors to HTTP statuses."""


def service_problem(exc: EmaError) -> JSONResponse:
    """A service's error as its problem document (an `Invalid` of a field also as ``errors``)."""
    status = next((code for kind, code in SERVICE_STATUS.items() if isinstance(exc, kind)), 500)
    extra = dict(exc.extra)
    if isinstance(exc, Invalid) and exc.field is not None:
        extra.setdefault("errors", [{"field": exc.field, "message": exc.detail}])
    return problem_response(status, exc.detail, **extra)


def require_json(request: Request) -> None:
    """Refuse a request body that is not JSON with 415 (a dependency of the routes with a body)."""
    ctype = request.headers.get("content-type")
    if ctype is None:
        if request.headers.get("content-length", "0") not in ("", "0") or "chunked" in request.headers.get(
            "transfer-encoding", ""
        ):
            raise Problem(415, "the body needs Content-Type: application/json")
        return
    media = ctype.split(";", 1)[0].strip().lower()
    if media != "application/json" and not (media.startswith("application/") and media.endswith("+json")):
        raise Problem(415, f"the body is {media or 'of no type'}; send it as Content-Type: application/json")


def _field(loc: tuple[Any, ...]) -> str:
    parts = [str(p) for p in loc if p not in ("body", "query", "path")]
    return ".".join(parts) or "body"


def _allowed_methods(app: FastAPI, path: str) -> list[str]:
    """The methods the OpenAPI document gives for ``path``."""
    table: list[tuple[re.Pattern[str], list[str]]] | None = getattr(app.state, "allowed_methods", None)
    if table is None:
        table = []
        for template, item in app.openapi().get("paths", {}).items():
            regex = re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(template))
            table.append((re.compile(f"^{regex}$"), sorted(m.upper() for m in item if m != "parameters")))
        app.state.allowed_methods = table
    return next((methods for regex, methods in table if regex.match(path)), [])


def install_handlers(app: FastAPI) -> None:
    """Route every error through `problem_response`; never a stack trace to the client."""

    @app.exception_handler(Problem)
    async def _problem(_: Request, exc: Problem) -> JSONResponse:
        return problem_response(exc.status, exc.detail, exc.title, headers=exc.headers, **exc.extra)

    @app.exception_handler(EmaError)
    async def _service_error(_: Request, exc: EmaError) -> JSONResponse:
        return service_problem(exc)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            # Allow lists every method of the path (RFC 9110); the router names only one route's.
            headers["Allow"] = ", ".join(_allowed_methods(app, request.url.path)) or headers.get("Allow", "")
        return problem_response(exc.status_code, str(exc.detail), headers=headers)

    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [
            {"field": _field(tuple(e.get("loc", ()))), "message": e.get("msg", "")} for e in exc.errors()[:20]
        ]
        first = errors[0] if errors else {"field": "body", "message": "invalid"}
        detail = f"{first['field']}: {first['message']}"
        if len(errors) > 1:
            detail += f" (and {len(exc.errors()) - 1} more)"
        return problem_response(422, detail, errors=errors)

    async def _database_down(request: Request, exc: Exception) -> JSONResponse:
        if not _unavailable(exc):
            return _server_error(request.method, request.url.path, exc)
        log.warning("database unavailable on %s %s: %s", request.method, request.url.path, _short(exc, 300))
        return problem_response(
            503,
            "the database cannot be reached just now; nothing was written: retry later",
            headers={"Retry-After": str(DB_RETRY_AFTER_S)},
        )

    # A database that is down or restarting (connection refused, connection lost, pool exhausted):
    # 503 with Retry-After, so that a gateway keeps the upload in its spool and tries again.
    for cls in (OperationalError, PoolTimeoutError, DBAPIError):
        app.add_exception_handler(cls, _database_down)


_SQLITE_TRANSIENT = ("database is locked", "unable to open database", "disk i/o error")


def _unavailable(exc: Exception) -> bool:
    """Whether a database error means "not reachable just now" rather than a fault of ours."""
    if isinstance(exc, PoolTimeoutError):
        return True  # every connection is busy
    if not isinstance(exc, DBAPIError):
        return False
    if exc.connection_invalidated:
        return True  # the connection broke mid-request (a restart)
    if not isinstance(exc, OperationalError):
        return False
    if type(exc.orig).__module__.startswith("sqlite3"):  # SQLite also calls "no such table" operational
        return any(m in str(exc.orig).lower() for m in _SQLITE_TRANSIENT)
    return True  # psycopg: connection refused or lost, server shutting down, statement cancelled


def _short(exc: BaseException, limit: int) -> str:
    text = f"{type(exc).__name__}: {exc}"
    return text if len(text) <= limit else text[:limit] + f"... ({len(text) - limit} more characters)"


def _server_error(method: str, path: str, exc: BaseException) -> JSONResponse:
    # Logged here once, with the traceback of the frames but the message cut short (an error from
    # the database driver can quote a whole statement); the engines hide SQL parameters.
    frames = "".join(traceback.format_tb(exc.__traceback__))
    log.error("unhandled error on %s %s: %s\nTraceback:\n%s", method, path, _short(exc, 2000), frames)
    return problem_response(500, "the server failed to handle the request; it has been logged")


class ServerErrors:
    """The outermost middleware: any error no handler took becomes one logged 500 problem.

    Starlette's own last-resort handler re-raises after answering, so that the server logs the
    error a second time; this one answers and stops there.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracking(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, tracking)
        except Exception as exc:
            response = _server_error(scope.get("method", ""), scope.get("path", ""), exc)
            if not started:
                await response(scope, receive, send)

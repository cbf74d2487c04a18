"""Request dependencies, typed: the app's state, settings, a database session, and who is calling.

Routes take what they need as parameters (``SettingsDep``, ``SessionDep``, ``PoolDep``,
``LocksDep``, ``MetricsDep``, ``SessionsDep``, ``TrendImagesDep``, or all of it as ``AppStateDep``)
instead of reading the untyped ``request.app.state``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from backend.auth import Principal, lookup_key, may
from backend.config import Settings
from backend.errors import Problem
from backend.locks import KeyedLocks
from backend.metrics import Metrics
from backend.services.analysis import AnalysisPool
from backend.trend_images import TrendImages

__all__ = [
    "AppState",
    "AppStateDep",
    "CurrentReader",
    "LocksDep",
    "MetricsDep",
    "PoolDep",
    "SessionDep",
    "SessionsDep",
    "SettingsDep",
    "TrendImagesDep",
    "requires",
]

_bearer = HTTPBearer(auto_error=False, description="an API key: `Authorization: Bearer <key>`")


@dataclass(frozen=True)
class AppState:
    """What `backend.app.create_app` puts on ``app.state``, typed.

    ``sessions``, ``pool``, ``locks`` and ``metrics`` exist while the app runs (its lifespan).
    """

    settings: Settings
    sessions: sessionmaker[Session]
    pool: AnalysisPool
    locks: KeyedLocks
    metrics: Metrics
    trend_images: TrendImages


def app_state(request: Request) -> AppState:
    s = request.app.state
    return AppState(s.settings, s.sessions, s.pool, s.locks, s.metrics, s.trend_images)


def app_settings(request: Request) -> Settings:
    """The settings the app was made with (`backend.config.get_settings` reads the environment)."""
    settings: Settings = request.app.state.settings
    return settings


def app_sessions(request: Request) -> sessionmaker[Session]:
    sessions: sessionmaker[Session] = request.app.state.sessions
    return sessions


def get_session(request: Request) -> Iterator[Session]:
    with app_sessions(request)() as session:
        yield session


def analysis_pool(request: Request) -> AnalysisPool:
    pool: AnalysisPool = request.app.state.pool
    return pool


def upload_locks(request: Request) -> KeyedLocks:
    locks: KeyedLocks = request.app.state.locks
    return locks


def app_metrics(request: Request) -> Metrics:
    metrics: Metrics = request.app.state.metrics
    return metrics


def trend_images(request: Request) -> TrendImages:
    images: TrendImages = request.app.state.trend_images
    return images


AppStateDep = Annotated[AppState, Depends(app_state)]
SettingsDep = Annotated[Settings, Depends(app_settings)]
SessionDep = Annotated[Session, Depends(get_session)]
SessionsDep = Annotated[sessionmaker[Session], Depends(app_sessions)]
PoolDep = Annotated[AnalysisPool, Depends(analysis_pool)]
LocksDep = Annotated[KeyedLocks, Depends(upload_locks)]
MetricsDep = Annotated[Metrics, Depends(app_metrics)]
TrendImagesDep = Annotated[TrendImages, Depends(trend_images)]
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]


def _principal(request: Request, credentials: HTTPAuthorizationCredentials | None) -> Principal | None:
    if credentials is None:
        return None
    failures = request.app.state.auth_failures
    client = request.client.host if request.client else "unknown"
    wait = failures.retry_after(client)
    if wait is not None:
        raise Problem(
            429,
            f"too many failed authentications from {client}; try again in {wait} s",
            headers={"Retry-After": str(wait)},
        )
    with app_sessions(request)() as session:
        who = lookup_key(session, credentials.credentials)
        if session.dirty:  # last_used_at, once a minute at most: best effort
            try:
                session.commit()
            except SQLAlchemyError:
                session.rollback()
    if who is None:
        failures.failed(client)
        raise Problem(401, "the API key is unknown or revoked; create one with `ema keys create --role ROLE`")
    return who


def get_reader(request: Request, credentials: Credentials) -> Principal:
    """Anyone with a key may read; without one only when public reads are switched on."""
    who = _principal(request, credentials)
    if who is not None:
        return who
    if app_settings(request).public_read:
        return Principal("public", "public")
    raise Problem(
        401,
        "this read needs an API key (Authorization: Bearer <key>); "
        "or start the server with EMA_PUBLIC_READ=1",
    )


CurrentReader = Annotated[Principal, Depends(get_reader)]


def requires(action: str) -> Callable[..., Principal]:
    """A dependency that admits only keys whose role may perform ``action``."""

    def check(request: Request, credentials: Credentials) -> Principal:
        who = _principal(request, credentials)
        if who is None:
            raise Problem(401, f"{action.replace('_', ' ')} needs an API key (Authorization: Bearer <key>)")
        if not may(who, action):
            raise Problem(403, f"a {who.role} key may not {action.replace('_', ' ')}")
        return who

    check.__name__ = f"requires_{action}"
    return check

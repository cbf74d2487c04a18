"""Request dependencies: settings, a database session, and who is calling."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session

from backend.auth import Principal, lookup_key, may
from backend.config import Settings
from backend.errors import Problem

__all__ = ["CurrentReader", "SessionDep", "SettingsDep", "requires"]

_bearer = HTTPBearer(auto_error=False, description="an API key: `Authorization: Bearer <key>`")


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_session(request: Request) -> Iterator[Session]:
    with request.app.state.sessions() as session:
        yield session


SettingsDep = Annotated[Settings, Depends(get_settings)]
SessionDep = Annotated[Session, Depends(get_session)]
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
    with request.app.state.sessions() as session:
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
    if request.app.state.settings.public_read:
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

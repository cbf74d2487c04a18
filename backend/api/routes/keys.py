"""API keys: who a key is (``GET /auth/whoami``), the roles; for admins: list keys (never the
secret) and revoke one."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Depends, Query
from pydantic import BaseModel, Field

from backend.api.deps import CurrentReader, SessionDep, requires
from backend.api.params import Offset, RowId
from backend.audit import audit
from backend.auth import PERMISSIONS, ROLES, Principal, key_prefix, list_keys, revoke_key
from backend.errors import PROBLEM
from contract.api.health import RolePublic, RolesPublic, WhoAmIPublic
from contract.errors import NotFound
from db.models import ApiKey

__all__ = ["KeyPublic", "KeysPublic", "router"]

router = APIRouter(tags=["keys"])


class KeyPublic(BaseModel):
    """An API key as an admin sees it: no secret, no hash; the prefix tells keys apart."""

    key_id: int
    name: str
    role: str
    prefix: str = Field(description="the first characters of the key, to recognise one you hold")
    created_at: datetime
    last_used_at: datetime | None = Field(description="to the minute; None: never used")
    revoked_at: datetime | None


class KeysPublic(BaseModel):
    data: list[KeyPublic]
    count: int


def key_public(k: ApiKey) -> KeyPublic:
    """The public form of a key row."""
    return KeyPublic(
        key_id=k.id,
        name=k.name,
        role=k.role,
        prefix=k.prefix,
        created_at=k.created_at,
        last_used_at=k.last_used_at,
        revoked_at=k.revoked_at,
    )


Admin = Annotated[Principal, Depends(requires("manage_keys"))]


@router.get("/keys", response_model=KeysPublic)
def read_keys(
    session: SessionDep,
    _: Admin,
    revoked: Annotated[bool, Query(description="include revoked keys")] = True,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
    offset: Offset = 0,
) -> KeysPublic:
    """Every API key (admin): id, name, role, prefix, created, last used, revoked; paginated
    (``count`` is the number of keys in all)."""
    rows = list_keys(session, revoked=revoked)
    return KeysPublic(data=[key_public(k) for k in rows[offset : offset + limit]], count=len(rows))


@router.post("/keys/{key_id}/revoke", response_model=KeyPublic, responses={404: PROBLEM})
def revoke(key_id: RowId, session: SessionDep, who: Admin) -> KeyPublic:
    """Revoke a key (admin): it is refused from its next request on. Revoking again changes nothing."""
    row = session.get(ApiKey, key_id)
    if row is None:
        raise NotFound(f"no API key {key_id} (GET /api/v1/keys lists them)")
    if row.revoked_at is None:
        revoke_key(session, key_id)
        audit(session, who, "key.revoke", str(key_id), name=row.name, role=row.role)
        session.commit()
    return key_public(row)


@router.get("/roles", response_model=RolesPublic)
def read_roles(_: CurrentReader) -> RolesPublic:
    """The roles of API keys, how their keys begin and what each may do besides reading (a read
    like any other; the server still decides every request: this lets a client show only what a
    key may do)."""
    data = [RolePublic(role=r, key_prefix=key_prefix(r), may=sorted(PERMISSIONS[r])) for r in ROLES]
    return RolesPublic(data=data, count=len(data))


@router.get("/auth/whoami", response_model=WhoAmIPublic)
def whoami(who: CurrentReader) -> WhoAmIPublic:
    """The presented key's name and role, as the server knows them (a revoked or unknown key is
    refused with 401); without a key, where the server allows public reads, ``public``. A client
    shows with this what a key may do; the server still decides every request."""
    return WhoAmIPublic(name=who.name, role=who.role, may=sorted(PERMISSIONS.get(who.role, frozenset())))

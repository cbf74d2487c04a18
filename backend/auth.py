"""API keys and roles. Keys are random tokens; only their SHA-256 is stored."""

from __future__ import annotations

import hashlib
import secrets
from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session

from db.models import ApiKey

__all__ = ["ROLES", "Principal", "create_key", "hash_key", "lookup_key", "may"]

ROLES = ("viewer", "maintainer", "gateway", "admin")

# What each role may do. Reads are separate: every role may read (and anyone, with public reads).
_GATEWAY = frozenset({"upload_test", "register_new_actuator", "read_test_requests", "update_test_request"})
_MAINTAINER = frozenset(
    {"upload_test", "register_new_actuator", "update_actuator", "ack_alarm", "rebaseline", "request_test",
     "read_test_requests"}
)  # fmt: skip
PERMISSIONS: dict[str, frozenset[str]] = {
    "viewer": frozenset(),
    "gateway": _GATEWAY,
    "maintainer": _MAINTAINER,
    # An admin may do all a maintainer may, what a gateway does with test requests, and more.
    "admin": _MAINTAINER | {"update_test_request", "fleet_settings", "manage_webhooks"},
}


@dataclass(frozen=True)
class Principal:
    """Who is calling: a key's name and role, or the anonymous public reader."""

    name: str
    role: str

    @property
    def anonymous(self) -> bool:
        return self.role == "public"


def may(principal: Principal, action: str) -> bool:
    """Whether ``principal`` may perform ``action``."""
    return action in PERMISSIONS.get(principal.role, frozenset())


def hash_key(key: str) -> str:
    """The stored form of a key."""
    return hashlib.sha256(key.encode()).hexdigest()


def create_key(session: Session, role: str, name: str = "") -> str:
    """Create a key with a role; returns the key itself, which is shown once and never stored."""
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}; use one of {', '.join(ROLES)}")
    key = f"ema_{role[:2]}_{secrets.token_urlsafe(32)}"
    session.add(ApiKey(name=name or f"{role} key", prefix=key[:12], key_hash=hash_key(key), role=role))
    return key


def lookup_key(session: Session, key: str) -> Principal | None:
    """The principal of a key, or None for an unknown or revoked key."""
    row = session.scalar(select(ApiKey).where(ApiKey.key_hash == hash_key(key), ApiKey.revoked_at.is_(None)))
    if row is None:
        return None
    return Principal(name=f"{row.name} ({row.prefix})", role=row.role)

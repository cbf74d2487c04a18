"""API keys and roles. Keys are random tokens; only their SHA-256 is stored."""

from __future__ import annotations

import hashlib
import secrets
from dataclasses import dataclass
from datetime import datetime, timedelta

from sqlalchemy import select
from sqlalchemy.orm import Session

from db.models import ApiKey, utcnow

__all__ = [
    "PERMISSIONS",
    "ROLES",
    "Principal",
    "create_key",
    "hash_key",
    "key_prefix",
    "list_keys",
    "lookup_key",
    "may",
    "revoke_key",
]

LAST_USED_STEP = timedelta(minutes=1)
"""``last_used_at`` is written at most this often per key (not one write per request)."""

ROLES = ("viewer", "maintainer", "gateway", "admin")

# What each role may do. Reads are separate: every role may read (and anyone, with public reads).
_GATEWAY = frozenset(
    {"upload_test", "register_new_actuator", "read_test_requests", "update_test_request", "report_live_loops"}
)
_MAINTAINER = frozenset(
    {"upload_test", "register_new_actuator", "update_actuator", "ack_alarm", "shelve_alarm", "rebaseline",
     "request_test", "read_test_requests"}
)  # fmt: skip
PERMISSIONS: dict[str, frozenset[str]] = {
    "viewer": frozenset(),
    "gateway": _GATEWAY,
    "maintainer": _MAINTAINER,
    # An admin may do all a maintainer may, what a gateway does with test requests, and more.
    "admin": _MAINTAINER
    | {"update_test_request", "report_live_loops", "fleet_settings", "manage_keys", "manage_webhooks"},
}


@dataclass(frozen=True)
class Principal:
    """Who is calling: a key's name, role and id, or the anonymous public reader.

    The name is what others see (``uploaded_by``, ``acknowledged_by``, the audit log); it never
    contains any part of the key.
    """

    name: str
    role: str
    key_id: int | None = None

    @property
    def anonymous(self) -> bool:
        return self.role == "public"


def may(principal: Principal, action: str) -> bool:
    """Whether ``principal`` may perform ``action``."""
    return action in PERMISSIONS.get(principal.role, frozenset())


def key_prefix(role: str) -> str:
    """How the keys of a role begin (``ema_ma_`` for a maintainer): the dashboard tells a key's role by it."""
    return f"ema_{role[:2]}_"


def hash_key(key: str) -> str:
    """The stored form of a key."""
    return hashlib.sha256(key.encode()).hexdigest()


def create_key(session: Session, role: str, name: str = "") -> str:
    """Create a key with a role; returns the key itself, which is shown once and never stored.

    Without a name the key is called ``<role> key <id>``.
    """
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}; use one of {', '.join(ROLES)}")
    key = f"{key_prefix(role)}{secrets.token_urlsafe(32)}"
    row = ApiKey(name=name or f"{role} key", prefix=key[:12], key_hash=hash_key(key), role=role)
    session.add(row)
    if not name:
        session.flush()
        row.name = f"{role} key {row.id}"
    return key


def lookup_key(session: Session, key: str, now: datetime | None = None) -> Principal | None:
    """The principal of a key, or None for an unknown or revoked key.

    Marks the key as used (``last_used_at``, to the minute); the caller commits.
    """
    row = session.scalar(select(ApiKey).where(ApiKey.key_hash == hash_key(key), ApiKey.revoked_at.is_(None)))
    if row is None:
        return None
    now = now or utcnow()
    if row.last_used_at is None or now - row.last_used_at >= LAST_USED_STEP:
        row.last_used_at = now
    return Principal(name=row.name, role=row.role, key_id=row.id)


def list_keys(session: Session, *, revoked: bool = True) -> list[ApiKey]:
    """The keys, oldest first (with the revoked ones unless ``revoked`` is False)."""
    query = select(ApiKey).order_by(ApiKey.id)
    if not revoked:
        query = query.where(ApiKey.revoked_at.is_(None))
    return list(session.scalars(query))


def revoke_key(session: Session, key_id: int, now: datetime | None = None) -> ApiKey | None:
    """Revoke a key (from its next request on); None if there is no such key. Idempotent."""
    row = session.get(ApiKey, key_id)
    if row is not None and row.revoked_at is None:
        row.revoked_at = now or utcnow()
    return row

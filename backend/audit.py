"""The audit log: every write, who did it and when."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from backend.auth import Principal
from db.models import AuditEntry

__all__ = ["audit"]


def audit(session: Session, who: Principal, action: str, target: str, **detail: Any) -> None:
    """Add an audit entry to the session (it commits with the change it describes)."""
    if who.key_id is not None:
        detail = {**detail, "key_id": who.key_id}
    session.add(AuditEntry(actor=who.name, role=who.role, action=action, target=target, detail=detail))

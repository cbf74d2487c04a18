"""Raw-data retention: signals expire by age and/or beyond the last N tests; analyses never do."""

from __future__ import annotations

from datetime import timedelta

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from backend.config import Settings
from db.models import Actuator, TestRun, utcnow

__all__ = ["purge_actuator", "purge_all"]


def purge_actuator(session: Session, a: Actuator, settings: Settings) -> int:
    """Drop the raw signals of ``a``'s tests that fall outside the retention; returns how many."""
    if settings.retention_days is None and settings.retention_last_n is None:
        return 0
    keep_ids: set[int] | None = None
    if settings.retention_last_n is not None:
        keep_ids = set(
            session.scalars(
                select(TestRun.id)
                .where(TestRun.actuator_pk == a.id)
                .order_by(TestRun.started_at.desc(), TestRun.id.desc())
                .limit(settings.retention_last_n)
            )
        )
    rows = session.execute(
        select(TestRun.id, TestRun.received_at).where(
            TestRun.actuator_pk == a.id, TestRun.raw_purged_at.is_(None)
        )
    ).all()
    cutoff = (
        utcnow() - timedelta(days=settings.retention_days) if settings.retention_days is not None else None
    )
    drop = [
        tid
        for tid, received in rows
        if (keep_ids is not None and tid not in keep_ids) or (cutoff is not None and received < cutoff)
    ]
    if drop:
        session.execute(update(TestRun).where(TestRun.id.in_(drop)).values(raw=None, raw_purged_at=utcnow()))
    return len(drop)


def purge_all(session: Session, settings: Settings) -> int:
    """Apply the retention to every actuator (at start and periodically)."""
    return sum(purge_actuator(session, a, settings) for a in session.scalars(select(Actuator)))

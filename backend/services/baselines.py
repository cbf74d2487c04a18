"""Which baseline an actuator's tests are compared with, and the first test time it covers."""

from __future__ import annotations

from datetime import UTC, datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from db.models import Actuator, Baseline, TestRun

__all__ = ["EPOCH", "baseline_since", "current_baseline"]

EPOCH = datetime(1970, 1, 1, tzinfo=UTC)  # the ``since`` of an actuator's first baseline


def current_baseline(session: Session, a: Actuator) -> Baseline | None:
    """The actuator's baseline in force: active, or forming after a re-baseline.

    There is at most one that is not superseded (`rebaseline` supersedes the others)."""
    return session.scalar(
        select(Baseline)
        .where(Baseline.actuator_pk == a.id, Baseline.state.in_(("active", "forming")))
        .order_by(Baseline.id.desc())
        .limit(1)
    )


def baseline_since(session: Session, b: Baseline) -> datetime:
    """The first test time a baseline covers. The first baseline of an actuator covers all its
    tests (stored as the epoch, so that a late upload of an older test still belongs to it): its
    first test's time, or when the baseline was made while there is none."""
    if b.since > EPOCH:
        return b.since
    first = session.scalar(select(func.min(TestRun.started_at)).where(TestRun.actuator_pk == b.actuator_pk))
    return _aware(first) if first is not None else _aware(b.created_at)


def _aware(t: datetime) -> datetime:
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)

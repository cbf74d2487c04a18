"""On-demand tests: a maintainer asks, a gateway claims, runs and completes.

A request is of a ``kind``: ``test`` (a perturbation test, ``ema.test/1``) or ``loop`` (a
closed-loop identification test on the live loop, ``ema.loop/1``). A gateway claims only the
kinds it says it runs, so one that knows only perturbation tests never takes a closed-loop
request. Claims and completions are conditional updates: of concurrent ones exactly one changes
the row, the others are a `Conflict`. Each function returns the request with its actuator's id.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import timedelta

from sqlalchemy import ColumnElement, func, select, update
from sqlalchemy.orm import Session

from backend.audit import audit
from backend.auth import Principal
from backend.services.lookup import get_actuator, with_actuator
from contract.errors import Conflict, Invalid
from db.models import Actuator, TestRequest, utcnow

__all__ = ["STALE_CLAIM", "claim_request", "complete_request", "create_request", "list_requests"]

STALE_CLAIM = timedelta(minutes=10)  # a claim never completed for this long goes back to pending

Found = tuple[TestRequest, str]  # the request and its actuator's id


def create_request(session: Session, who: Principal, actuator_id: str, kind: str) -> Found:
    """A new pending request for a test of ``kind`` on the actuator (`NotFound` if unregistered)."""
    a = get_actuator(session, actuator_id)
    r = TestRequest(actuator_pk=a.id, state="pending", requested_by=who.name, kind=kind)
    session.add(r)
    session.flush()
    audit(session, who, "test_request.create", actuator_id, request_id=r.id, kind=kind)
    session.commit()
    return r, a.actuator_id


def list_requests(
    session: Session,
    states: Sequence[str] | None,
    kinds: Sequence[str] | None,
    actuator_id: str | None,
    limit: int,
    offset: int,
) -> tuple[list[Found], int]:
    """A page of requests, oldest first, and how many match; stale claims are requeued first."""
    _requeue_stale(session)
    where: list[ColumnElement[bool]] = []
    if states:
        where.append(TestRequest.state.in_(states))
    if kinds:
        where.append(TestRequest.kind.in_(kinds))
    if actuator_id:
        where.append(Actuator.actuator_id == actuator_id)
    base = select(TestRequest, Actuator.actuator_id).join(Actuator, Actuator.id == TestRequest.actuator_pk)
    base = base.where(*where)
    count = session.scalar(select(func.count()).select_from(base.subquery())) or 0
    rows = session.execute(base.order_by(TestRequest.id).limit(limit).offset(offset))
    return [(r, aid) for r, aid in rows], count


def claim_request(session: Session, who: Principal, request_id: int, runs: Sequence[str]) -> Found:
    """Take a pending request for a gateway that runs the kinds ``runs``.

    Raises
    ------
    NotFound
        No such request.
    Conflict
        It asks for a kind the gateway does not run, or it is not pending (another took it).
    """
    r, _aid = _load(session, request_id)
    if r.kind not in runs:
        raise Conflict(
            f"test request {request_id} asks for a {r.kind!r} test; this gateway runs "
            f"{', '.join(repr(k) for k in runs)} (claim with kind={r.kind} if it runs that kind)"
        )
    done = session.execute(
        update(TestRequest)
        .where(TestRequest.id == request_id, TestRequest.state == "pending")
        .values(state="running", claimed_at=utcnow(), claimed_by=who.name)
    )
    if done.rowcount != 1:  # type: ignore[attr-defined]
        session.rollback()
        r, _aid = _load(session, request_id)
        raise Conflict(f"test request {request_id} is {r.state}, not pending")
    session.commit()
    r, aid = _load(session, request_id)
    session.refresh(r)
    return r, aid


def complete_request(
    session: Session, who: Principal, request_id: int, ok: bool, test_uid: str | None, detail: str
) -> Found:
    """The outcome of a claimed request: the uploaded test (``ok``), or why there is none.

    Raises
    ------
    NotFound
        No such request.
    Conflict
        It is not running (never claimed, or completed already).
    Invalid
        ``ok`` without a ``test_uid``.
    """
    r, aid = _load(session, request_id)
    if r.state != "running":
        raise Conflict(f"test request {request_id} is {r.state}; only a running request can be completed")
    if ok and not test_uid:
        raise Invalid("test_uid: required when ok is true", field="test_uid")
    # Conditional on the state: of concurrent completions exactly one changes the row.
    done = session.execute(
        update(TestRequest)
        .where(TestRequest.id == request_id, TestRequest.state == "running")
        .values(state="done" if ok else "failed", completed_at=utcnow(), test_uid=test_uid, detail=detail)
        .execution_options(synchronize_session=False)
    )
    session.refresh(r)
    if done.rowcount != 1:  # type: ignore[attr-defined]
        session.rollback()
        raise Conflict(f"test request {request_id} is {r.state}; only a running request can be completed")
    audit(session, who, "test_request.complete", aid, request_id=r.id, ok=ok, test_uid=test_uid)
    session.commit()
    return r, aid


def _requeue_stale(session: Session) -> None:
    cutoff = utcnow() - STALE_CLAIM
    stale = (TestRequest.state == "running") & (TestRequest.claimed_at < cutoff)
    changed = session.execute(
        update(TestRequest).where(stale).values(state="pending", claimed_by=None, claimed_at=None)
    )
    if changed.rowcount:  # type: ignore[attr-defined]
        session.commit()


def _load(session: Session, request_id: int) -> Found:
    r, a = with_actuator(session, TestRequest, TestRequest.id == request_id, f"no test request {request_id}")
    return r, a.actuator_id

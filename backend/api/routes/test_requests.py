"""On-demand tests: a maintainer asks, a gateway claims, runs and completes.

A request is of a ``kind``: ``test`` (the default: a perturbation test, ``ema.test/1``) or
``loop`` (a closed-loop identification test on the live loop, ``ema.loop/1``). A gateway claims
only the kinds it says it runs (``kind`` on the claim, ``test`` by default), so one that knows only
perturbation tests never takes a closed-loop request for one.
"""

from __future__ import annotations

import uuid
from datetime import datetime, timedelta
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import ColumnElement, func, select, update
from sqlalchemy.orm import Session

from backend.api.deps import SessionDep, requires
from backend.api.params import ActuatorIdPath, ActuatorIdQuery, Offset, RowId
from backend.audit import audit
from backend.auth import Principal
from backend.errors import BODY_ERRORS, PROBLEM, Problem, require_json
from backend.services.lookup import get_actuator, with_actuator
from contract.api.schemas import Detail
from db.models import Actuator, TestRequest, utcnow

__all__ = ["router"]

router = APIRouter(tags=["test-requests"])
State = Literal["pending", "running", "done", "failed"]
Kind = Literal["test", "loop"]
KIND_DOC = "test: a perturbation test (ema.test/1); loop: a closed-loop identification test (ema.loop/1)"


class TestRequestPublic(BaseModel):
    """A request for a test and what became of it."""

    __test__ = False
    request_id: int
    actuator_id: str
    kind: Kind = Field(description=KIND_DOC)
    state: State
    requested_at: datetime
    requested_by: str
    claimed_at: datetime | None
    claimed_by: str | None
    completed_at: datetime | None
    test_uid: str | None
    detail: str


class TestRequestsPublic(BaseModel):
    __test__ = False
    data: list[TestRequestPublic]
    count: int


class CompleteRequest(BaseModel):
    """The gateway's answer: the uploaded test (``ok`` true, ``test_uid`` required: the ``ema.test/1``
    record, or the ``ema.loop/1`` record of a ``loop`` request), or why there is none."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "if": {"properties": {"ok": {"const": True}}, "required": ["ok"]},
            "then": {"required": ["test_uid"], "properties": {"test_uid": {"type": "string"}}},
        },
    )
    ok: bool = Field(strict=True)
    test_uid: uuid.UUID | None = Field(default=None, description="the uploaded test (required when ok)")
    detail: Detail = ""


STALE_CLAIM = timedelta(minutes=10)


def _requeue_stale(session: Session) -> None:
    cutoff = utcnow() - STALE_CLAIM
    stale = (TestRequest.state == "running") & (TestRequest.claimed_at < cutoff)
    changed = session.execute(
        update(TestRequest).where(stale).values(state="pending", claimed_by=None, claimed_at=None)
    )
    if changed.rowcount:  # type: ignore[attr-defined]
        session.commit()


def _public(r: TestRequest, actuator_id: str) -> TestRequestPublic:
    return TestRequestPublic(
        request_id=r.id,
        actuator_id=actuator_id,
        kind="loop" if r.kind == "loop" else "test",
        state=r.state,
        requested_at=r.requested_at,
        requested_by=r.requested_by,
        claimed_at=r.claimed_at,
        claimed_by=r.claimed_by,
        completed_at=r.completed_at,
        test_uid=r.test_uid,
        detail=r.detail,
    )


def _load(session: Session, request_id: int) -> tuple[TestRequest, str]:
    r, a = with_actuator(session, TestRequest, TestRequest.id == request_id, f"no test request {request_id}")
    return r, a.actuator_id


@router.post(
    "/actuators/{actuator_id}/test-requests",
    status_code=201,
    response_model=TestRequestPublic,
    responses={404: PROBLEM},
)
def request_test(
    actuator_id: ActuatorIdPath,
    session: SessionDep,
    who: Annotated[Principal, Depends(requires("request_test"))],
    kind: Annotated[Kind, Query(description=KIND_DOC)] = "test",
) -> TestRequestPublic:
    """Ask the actuator's gateway for a new test: a perturbation test (``kind=test``, the default;
    it runs when the actuator is idle) or a closed-loop identification test (``kind=loop``; it runs
    on the live loop of a gateway that controls the actuator, which keeps control)."""
    a = get_actuator(session, actuator_id)
    r = TestRequest(actuator_pk=a.id, state="pending", requested_by=who.name, kind=kind)
    session.add(r)
    session.flush()
    audit(session, who, "test_request.create", actuator_id, request_id=r.id, kind=kind)
    session.commit()
    return _public(r, a.actuator_id)


@router.get("/test-requests", response_model=TestRequestsPublic)
def list_requests(
    session: SessionDep,
    _: Annotated[Principal, Depends(requires("read_test_requests"))],
    state: Annotated[list[State] | None, Query()] = None,
    kind: Annotated[list[Kind] | None, Query(description="only these kinds (default: all)")] = None,
    actuator_id: ActuatorIdQuery = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
    offset: Offset = 0,
) -> TestRequestsPublic:
    """Test requests, oldest first (a gateway polls ``state=pending``).

    A request claimed more than ten minutes ago and never completed (its gateway died) goes back
    to ``pending``, so another gateway can take it."""
    _requeue_stale(session)
    where: list[ColumnElement[bool]] = []
    if state:
        where.append(TestRequest.state.in_(state))
    if kind:
        where.append(TestRequest.kind.in_(kind))
    if actuator_id:
        where.append(Actuator.actuator_id == actuator_id)
    base = select(TestRequest, Actuator.actuator_id).join(Actuator, Actuator.id == TestRequest.actuator_pk)
    base = base.where(*where)
    count = session.scalar(select(func.count()).select_from(base.subquery())) or 0
    rows = session.execute(base.order_by(TestRequest.id).limit(limit).offset(offset))
    return TestRequestsPublic(data=[_public(r, aid) for r, aid in rows], count=count)


@router.post(
    "/test-requests/{request_id}/claim",
    response_model=TestRequestPublic,
    responses={404: PROBLEM, 409: PROBLEM},
)
def claim(
    request_id: RowId,
    session: SessionDep,
    who: Annotated[Principal, Depends(requires("update_test_request"))],
    kind: Annotated[
        list[Kind] | None, Query(description="the kinds this gateway runs (default: test only)")
    ] = None,
) -> TestRequestPublic:
    """Take a pending request (exactly one gateway gets it: the update is conditional).

    A request of a kind the gateway does not say it runs is not claimed (409): a gateway that
    predates closed-loop requests never runs a perturbation test for one."""
    runs = kind or ["test"]
    r, _aid = _load(session, request_id)
    if r.kind not in runs:
        raise Problem(
            409,
            f"test request {request_id} asks for a {r.kind!r} test; this gateway runs "
            f"{', '.join(repr(k) for k in runs)} (claim with kind={r.kind} if it runs that kind)",
        )
    done = session.execute(
        update(TestRequest)
        .where(TestRequest.id == request_id, TestRequest.state == "pending")
        .values(state="running", claimed_at=utcnow(), claimed_by=who.name)
    )
    if done.rowcount != 1:  # type: ignore[attr-defined]
        session.rollback()
        r, _aid = _load(session, request_id)
        raise Problem(409, f"test request {request_id} is {r.state}, not pending")
    session.commit()
    r, aid = _load(session, request_id)
    session.refresh(r)
    return _public(r, aid)


@router.post(
    "/test-requests/{request_id}/complete",
    response_model=TestRequestPublic,
    responses={404: PROBLEM, 409: PROBLEM, **BODY_ERRORS},
    dependencies=[Depends(require_json)],
)
def complete(
    request_id: RowId,
    body: CompleteRequest,
    session: SessionDep,
    who: Annotated[Principal, Depends(requires("update_test_request"))],
) -> TestRequestPublic:
    """Report the outcome of a claimed request: the uploaded test, or the reason for failing."""
    r, aid = _load(session, request_id)
    if r.state != "running":
        raise Problem(409, f"test request {request_id} is {r.state}; only a running request can be completed")
    if body.ok and not body.test_uid:
        raise Problem(422, "test_uid: required when ok is true")
    test_uid = str(body.test_uid) if body.test_uid is not None else None
    # Conditional on the state: of concurrent completions exactly one changes the row.
    done = session.execute(
        update(TestRequest)
        .where(TestRequest.id == request_id, TestRequest.state == "running")
        .values(
            state="done" if body.ok else "failed",
            completed_at=utcnow(),
            test_uid=test_uid,
            detail=body.detail,
        )
        .execution_options(synchronize_session=False)
    )
    session.refresh(r)
    if done.rowcount != 1:  # type: ignore[attr-defined]
        session.rollback()
        raise Problem(409, f"test request {request_id} is {r.state}; only a running request can be completed")
    audit(session, who, "test_request.complete", aid, request_id=r.id, ok=body.ok, test_uid=test_uid)
    session.commit()
    return _public(r, aid)

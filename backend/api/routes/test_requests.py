"""On-demand tests: a maintainer asks, a gateway claims, runs and completes.

A request is of a ``kind``: ``test`` (the default: a perturbation test, ``ema.test/1``) or
``loop`` (a closed-loop identification test on the live loop, ``ema.loop/1``). A gateway claims
only the kinds it says it runs (``kind`` on the claim, ``test`` by default), so one that knows only
perturbation tests never takes a closed-loop request for one.
"""

from __future__ import annotations

import uuid
from datetime import datetime
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query
from pydantic import BaseModel, ConfigDict, Field

from backend.api.deps import SessionDep, requires
from backend.api.params import ActuatorIdPath, ActuatorIdQuery, Offset, RowId
from backend.auth import Principal
from backend.errors import BODY_ERRORS, PROBLEM, require_json
from backend.services import test_requests as requests
from contract.api.schemas import Detail
from db.models import TestRequest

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


def _public(found: tuple[TestRequest, str]) -> TestRequestPublic:
    r, actuator_id = found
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
    return _public(requests.create_request(session, who, actuator_id, kind))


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
    found, count = requests.list_requests(session, state, kind, actuator_id, limit, offset)
    return TestRequestsPublic(data=[_public(f) for f in found], count=count)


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
    return _public(requests.claim_request(session, who, request_id, kind or ["test"]))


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
    test_uid = str(body.test_uid) if body.test_uid is not None else None
    return _public(requests.complete_request(session, who, request_id, body.ok, test_uid, body.detail))

"""Closed-loop identification records: ``POST /loop-tests`` (``ema.loop/1``, idempotent on test_uid),
one record's result, and an actuator's trend of the four load parameters.

A record is identified (`actuator.identification.closed_loop`) before anything is written, and stored in one
transaction: a malformed body is a 422 and leaves nothing behind; a record the identification
refuses is stored with its reasons (an answer, like a refused perturbation test).
"""

from __future__ import annotations

import hashlib
import json
from datetime import datetime
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from pydantic import BaseModel
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from actuator.identification.records import identify_record
from backend.api.deps import CurrentReader, SessionDep, SessionsDep, SettingsDep, requires
from backend.api.params import ActuatorIdPath, Offset, TestUid
from backend.auth import Principal
from backend.config import Settings
from backend.errors import BODY_ERRORS, PROBLEM, require_json
from backend.services.lookup import get_actuator, with_actuator
from backend.services.loop_trend import refresh_loop_alarms
from backend.storage import json_safe
from contract.errors import Conflict, Invalid, NotFound
from contract.loop_record import LoopRecord, LoopRecordError, parse_loop_record
from db.models import LOOP_PARAMS, Actuator, LoopTestRun

__all__ = ["LoopTestPublic", "LoopTestsPublic", "router"]

router = APIRouter(tags=["loop-tests"])

# As for ema.test/1 (backend.api.routes.tests): the record's schema goes to components.schemas.
_LOOP_SCHEMA = LoopRecord.model_json_schema(by_alias=True, ref_template="#/components/schemas/{model}")
RECORD_DEFS = {
    "LoopRecord": {k: v for k, v in _LOOP_SCHEMA.items() if k != "$defs"},
    **_LOOP_SCHEMA["$defs"],
}


class LoopTestPublic(BaseModel):
    """A stored closed-loop identification: the ``ema identify-loop`` result and where it came from."""

    test_uid: str
    actuator_id: str
    started_at: datetime
    received_at: datetime
    sample_rate_hz: float | None
    n_samples: int
    force_per_unit: float
    parameters: dict[str, float]
    std: dict[str, float]
    fit_percent: dict[str, float]
    accepted: bool
    reasons: list[str]


class LoopTestsPublic(BaseModel):
    """A page of an actuator's closed-loop identifications, newest first."""

    data: list[LoopTestPublic]
    count: int


def _public(t: LoopTestRun, actuator_id: str) -> LoopTestPublic:
    return LoopTestPublic(
        test_uid=t.test_uid,
        actuator_id=actuator_id,
        started_at=t.started_at,
        received_at=t.received_at,
        sample_rate_hz=t.sample_rate_hz,
        n_samples=t.n_samples,
        force_per_unit=t.force_per_unit,
        parameters=t.parameters(),
        std=t.stds(),
        fit_percent={} if t.fit_position is None else {"position": t.fit_position},
        accepted=t.accepted,
        reasons=list(t.reasons),
    )


def _parse(body: bytes) -> tuple[LoopRecord, str]:
    try:
        data = json.loads(body, parse_constant=_no_constant)
    except (json.JSONDecodeError, UnicodeDecodeError, ValueError) as exc:
        raise Invalid(f"the body is not strict JSON: {exc}") from None
    try:
        record = parse_loop_record(data)
    except LoopRecordError as exc:
        raise Invalid(f"not an ema.loop/1 record: {exc}") from None
    digest = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()
    return record, digest


def _no_constant(name: str) -> None:
    raise ValueError(f"{name} is not valid JSON")


@router.post(
    "/loop-tests",
    status_code=201,
    response_model=LoopTestPublic,
    summary="Upload a closed-loop identification record (ema.loop/1) and get its four parameters",
    responses={
        200: {
            "model": LoopTestPublic,
            "description": "the same record was uploaded before: the stored result",
        },
        404: {**PROBLEM, "description": "unknown actuator (register it first)"},
        409: {**PROBLEM, "description": "test_uid used for a different record"},
        **BODY_ERRORS,
        422: {**PROBLEM, "description": "malformed record: which field and why"},
    },
    dependencies=[Depends(require_json)],
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/LoopRecord"}}},
        }
    },
)
async def upload_loop_test(
    request: Request,
    sessions: SessionsDep,
    settings: SettingsDep,
    who: Annotated[Principal, Depends(requires("upload_test"))],
) -> JSONResponse:
    """Identify and store a closed-loop record. The same record again (same test_uid and content)
    returns 200 with the stored result and changes nothing, so a gateway can retry safely."""
    record, digest = _parse(await request.body())
    status, payload = await run_in_threadpool(_store, sessions, record, digest, who, settings)
    return JSONResponse(payload, status_code=status)


def _store(
    sessions: sessionmaker[Session], record: LoopRecord, digest: str, who: Principal, settings: Settings
) -> tuple[int, dict[str, Any]]:
    uid = str(record.test_uid)
    with sessions() as session:
        found = _existing(session, uid, digest)
        if found is not None:
            return 200, found
        # FOR UPDATE (PostgreSQL): two uploads of one actuator assess its loop trend one at a time
        a = session.scalar(
            select(Actuator).where(Actuator.actuator_id == record.actuator_id).with_for_update()
        )
        if a is None:
            raise NotFound(
                f"actuator {record.actuator_id!r} is not registered; register it first with "
                "POST /api/v1/actuators",
                actuator_id=record.actuator_id,
            )
        result = identify_record(record)
        t = LoopTestRun(
            test_uid=uid,
            actuator_pk=a.id,
            started_at=record.started_at,
            uploaded_by=who.name,
            digest=digest,
            sample_rate_hz=record.sample_rate_hz,
            n_samples=len(record.signals.x),
            force_per_unit=record.axis.force_per_unit,
            accepted=result.accepted,
            reasons=list(result.reasons),
            # a fit that overflowed has NaN or infinite figures: stored as none (PostgreSQL's
            # JSON has no NaN, and the answer could not be written)
            fit_position=json_safe(result.fit_percent.get("position")),
            diagnostics=json_safe(result.diagnostics),
        )
        if result.accepted:
            for k in LOOP_PARAMS:
                setattr(t, f"p_{k}", float(result.parameters[k]))
                setattr(t, f"s_{k}", float(result.std[k]))
        session.add(t)
        try:
            if result.accepted:
                session.flush()
                refresh_loop_alarms(session, a, settings)
            session.commit()
        except IntegrityError:  # the same test_uid committed concurrently: look again
            session.rollback()
            found = _existing(session, uid, digest)
            if found is None:
                raise
            return 200, found
        return 201, _public(t, a.actuator_id).model_dump(mode="json")


def _existing(session: Session, uid: str, digest: str) -> dict[str, Any] | None:
    row = session.execute(
        select(LoopTestRun, Actuator.actuator_id)
        .join(Actuator, Actuator.id == LoopTestRun.actuator_pk)
        .where(LoopTestRun.test_uid == uid)
    ).first()
    if row is None:
        return None
    if row[0].digest != digest:
        raise Conflict(
            f"test_uid {uid} was already used for a different record; every record needs its own UUID"
        )
    return _public(row[0], row[1]).model_dump(mode="json")


@router.get("/loop-tests/{test_uid}", response_model=LoopTestPublic, responses={404: PROBLEM})
def get_loop_test(test_uid: TestUid, session: SessionDep, _: CurrentReader) -> LoopTestPublic:
    """One closed-loop identification."""
    run, a = with_actuator(
        session,
        LoopTestRun,
        LoopTestRun.test_uid == str(test_uid),
        f"no closed-loop test with test_uid {test_uid!r}",
    )
    return _public(run, a.actuator_id)


@router.get("/actuators/{actuator_id}/loop-tests", response_model=LoopTestsPublic, responses={404: PROBLEM})
def list_loop_tests(
    actuator_id: ActuatorIdPath,
    session: SessionDep,
    _: CurrentReader,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Offset = 0,
) -> LoopTestsPublic:
    """An actuator's closed-loop identifications, newest first: the trend of mass, viscous and
    Coulomb friction and offset at the load."""
    a = get_actuator(session, actuator_id)
    count = session.scalar(select(func.count()).where(LoopTestRun.actuator_pk == a.id)) or 0
    rows = session.scalars(
        select(LoopTestRun)
        .where(LoopTestRun.actuator_pk == a.id)
        .order_by(LoopTestRun.started_at.desc(), LoopTestRun.id.desc())
        .limit(limit)
        .offset(offset)
    ).all()
    return LoopTestsPublic(data=[_public(t, actuator_id) for t in rows], count=int(count))

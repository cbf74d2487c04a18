"""Upload and read tests: ``POST /tests`` (idempotent on test_uid), test detail, raw data."""

from __future__ import annotations

import asyncio
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError

from backend.api.deps import CurrentReader, SessionDep, requires
from backend.auth import Principal
from backend.errors import PROBLEM, Problem
from backend.ingest import store_upload
from backend.model_output import model_output
from backend.schemas import TestPublic
from backend.storage import unpack_signals
from backend.views import test_public
from db.models import Actuator, TestRun
from ema.record import TestRecord

__all__ = ["router"]

router = APIRouter(tags=["tests"])

# The record's schema lives in components.schemas (see backend.app), so that its $refs resolve
# from the document root and strict OpenAPI tools (client generators) accept the document.
RECORD_SCHEMA = TestRecord.model_json_schema(by_alias=True, ref_template="#/components/schemas/{model}")
RECORD_DEFS = {
    "TestRecord": {k: v for k, v in RECORD_SCHEMA.items() if k != "$defs"},
    **RECORD_SCHEMA["$defs"],
}


@router.post(
    "/tests",
    status_code=201,
    response_model=TestPublic,
    summary="Upload a test record (ema.test/1) and get its analysis",
    responses={
        200: {"model": TestPublic, "description": "the same record was uploaded before: the stored result"},
        404: {**PROBLEM, "description": "unknown actuator (register it first)"},
        409: {**PROBLEM, "description": "test_uid used for a different record, or constants contradict"},
        413: {**PROBLEM, "description": "body too large"},
        422: {**PROBLEM, "description": "malformed record: which field and why"},
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/TestRecord"}}},
        }
    },
)
async def upload_test(
    request: Request, who: Annotated[Principal, Depends(requires("upload_test"))]
) -> JSONResponse:
    """Analyse and store a perturbation test. Repeating the same record (same test_uid and
    content) returns 200 with the stored result and changes nothing, so a gateway can retry
    safely."""
    body = await request.body()
    with request.app.state.metrics.analysis_seconds.time():
        done = await request.app.state.pool.process(body)
    if done.error is not None:
        request.app.state.metrics.upload(422, None)
        raise Problem(422, done.error)
    lock = request.app.state.locks.setdefault(done.meta["actuator_id"], asyncio.Lock())
    async with lock:  # one actuator's health series is updated by one upload at a time
        status, payload = await run_in_threadpool(_store, request, done, who)
    request.app.state.metrics.upload(status, payload)
    return JSONResponse(payload, status_code=status)


def _store(request: Request, done: Any, who: Principal) -> tuple[int, dict[str, Any]]:
    sessions = request.app.state.sessions
    settings = request.app.state.settings
    for attempt in range(2):
        with sessions() as session:
            try:
                status, t, a = store_upload(session, done, who, settings)
                session.commit()
                return status, test_public(t, a.actuator_id, t.health).model_dump(mode="json")
            except IntegrityError:
                # The same test_uid (or a new actuator) committed concurrently: look again.
                session.rollback()
                if attempt:
                    raise
    raise AssertionError("unreachable")


def _load(session: SessionDep, test_uid: str) -> tuple[TestRun, Actuator]:
    row = session.execute(
        select(TestRun, Actuator)
        .join(Actuator, Actuator.id == TestRun.actuator_pk)
        .where(TestRun.test_uid == test_uid)
    ).first()
    if row is None:
        raise Problem(404, f"no test with test_uid {test_uid!r}")
    return row[0], row[1]


@router.get("/tests/{test_uid}", response_model=TestPublic, responses={404: PROBLEM})
def get_test(test_uid: str, session: SessionDep, _: CurrentReader) -> TestPublic:
    """One test with its analysis and its health against the baseline."""
    t, a = _load(session, test_uid)
    return test_public(t, a.actuator_id, t.health)


@router.get("/tests/{test_uid}/raw", responses={404: PROBLEM, 410: PROBLEM})
def get_raw(test_uid: str, session: SessionDep, _: CurrentReader) -> JSONResponse:
    """The raw signals and the identified model's current and speed, for plotting (paper Fig. 9).

    Columns: ``t`` [s], ``u`` [V], ``i`` [A], ``w`` [rad/s], ``x`` [m] (when recorded) and, for an
    accepted test, ``model_i`` [A] and ``model_w`` [rad/s]."""
    t, a = _load(session, test_uid)
    if t.raw_purged_at is not None:
        raise Problem(
            410,
            f"the raw signals of test {test_uid} were dropped by the retention policy on "
            f"{t.raw_purged_at:%Y-%m-%d}; its analysis is kept",
        )
    blob = session.scalar(select(TestRun.raw).where(TestRun.id == t.id))
    if not blob:
        raise Problem(410, f"test {test_uid} has no stored signals (its record had unequal signal lengths)")
    signals = unpack_signals(blob)
    rate = t.sample_rate_hz or 1.0
    out: dict[str, Any] = {
        "test_uid": t.test_uid,
        "actuator_id": a.actuator_id,
        "sample_rate_hz": t.sample_rate_hz,
    }
    out["t"] = (np.arange(t.n_samples) / rate).round(9).tolist()
    out.update({k: v.tolist() for k, v in signals.items()})
    if t.accepted:
        model = model_output(t.parameters(), signals["u"], rate, a.amplifier_gain, t.diagnostics)
        out["model_i"], out["model_w"] = model[0].tolist(), model[1].tolist()
    return JSONResponse(out)

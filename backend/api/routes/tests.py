"""Upload and read tests: ``POST /tests`` (idempotent on test_uid), test detail, raw data."""

from __future__ import annotations

import uuid
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, StreamingResponse
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError

from backend.api.deps import AppState, AppStateDep, CurrentReader, SessionDep, SessionsDep, requires
from backend.api.params import TestUid
from backend.auth import Principal
from backend.errors import BODY_ERRORS, PROBLEM, require_json
from backend.raw_signals import decimated, json_chunks, npy_bytes, raw_signals
from backend.services.ingest import store_upload
from backend.services.like_units import thermal_of
from backend.services.lookup import with_actuator
from backend.services.public import test_public
from contract.api.health import RawSignalsPublic
from contract.api.schemas import TestPublic
from contract.errors import Gone, Invalid
from contract.record import TestRecord
from db.models import Actuator, TestRun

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
        **BODY_ERRORS,
        422: {**PROBLEM, "description": "malformed record: which field and why"},
    },
    dependencies=[Depends(require_json)],
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/TestRecord"}}},
        }
    },
)
async def upload_test(
    request: Request, state: AppStateDep, who: Annotated[Principal, Depends(requires("upload_test"))]
) -> JSONResponse:
    """Analyse and store a perturbation test. Repeating the same record (same test_uid and
    content) returns 200 with the stored result and changes nothing, so a gateway can retry
    safely."""
    body = await request.body()
    with state.metrics.analysis_seconds.time():
        done = await state.pool.process(body)
    if done.error is not None:
        state.metrics.upload(422, None)
        raise Invalid(done.error)
    assert done.meta is not None  # set on every record the pool could read
    # one actuator's health series is updated by one upload at a time
    async with state.locks.hold(done.meta["actuator_id"]):
        status, payload = await run_in_threadpool(_store, state, done, who)
    state.metrics.upload(status, payload)
    return JSONResponse(payload, status_code=status)


def _store(state: AppState, done: Any, who: Principal) -> tuple[int, dict[str, Any]]:
    sessions, settings = state.sessions, state.settings
    # Up to two concurrent conflicts can each need a retry: the new actuator registered by another
    # upload, then this very test_uid committed by another process.
    for attempt in range(3):
        with sessions() as session:
            try:
                stored = store_upload(session, done, who, settings)
                session.commit()
                t, a = stored.test, stored.actuator
                payload = test_public(t, a.actuator_id, t.health, thermal_of(a)).model_dump(mode="json")
                return 201 if stored.new else 200, payload
            except IntegrityError:
                # The same test_uid (or a new actuator) committed concurrently: look again.
                session.rollback()
                if attempt == 2:
                    raise
    raise AssertionError("unreachable")


def _load(session: SessionDep, test_uid: uuid.UUID) -> tuple[TestRun, Actuator]:
    return with_actuator(
        session, TestRun, TestRun.test_uid == str(test_uid), f"no test with test_uid {test_uid!r}"
    )


@router.get("/tests/{test_uid}", response_model=TestPublic, responses={404: PROBLEM})
def get_test(test_uid: TestUid, session: SessionDep, _: CurrentReader) -> TestPublic:
    """One test with its analysis and its health against the baseline."""
    t, a = _load(session, test_uid)
    return test_public(t, a.actuator_id, t.health, thermal_of(a), settings=True)


RAW_FORMATS = Literal["json", "npy"]


@router.get(
    "/tests/{test_uid}/raw",
    response_model=RawSignalsPublic,
    responses={
        200: {
            "content": {"application/json": {}, "application/x-npy": {}},
            "description": "the signals: JSON columns, an NPY table, or with max_points a min/max view",
        },
        404: PROBLEM,
        410: PROBLEM,
    },
)
def get_raw(
    test_uid: TestUid,
    request: Request,
    sessions: SessionsDep,
    _: CurrentReader,
    format: Annotated[RAW_FORMATS, Query(description="json (columns) or npy (a binary table)")] = "json",
    max_points: Annotated[
        int | None,
        Query(ge=2, le=1_000_000, description="at most this many buckets, each with min and max (JSON)"),
    ] = None,
) -> Response:
    """The raw signals and the identified model's current and speed, for plotting (paper Fig. 9).

    Columns: ``t`` [s], ``u`` [V], ``i`` [A], ``w`` [rad/s], ``x`` [m] (when recorded) and, for an
    accepted test, ``model_i`` [A] and ``model_w`` [rad/s]; a missing sample is ``null``.
    ``format=npy``: one structured NumPy array (NPY 1.0), a row per sample, ``t`` float64 and the
    others the stored float32, missing samples NaN. ``max_points=N``: at most N buckets, each
    with ``t`` of its first sample and per signal ``<name>_min``/``<name>_max``, so that every
    spike survives in a plot. The JSON is streamed, so a long test starts arriving at once."""
    with sessions() as session:  # closed before the answer is written
        t, a = _load(session, test_uid)
        if t.raw_purged_at is not None:
            raise Gone(
                f"the raw signals of test {test_uid} were dropped by the retention policy on "
                f"{t.raw_purged_at:%Y-%m-%d}; its analysis is kept",
            )
        blob = session.scalar(select(TestRun.raw).where(TestRun.id == t.id))
        # the model output is the voltage-driven model's: a current-driven test has none
        voltage_driven = t.accepted and t.input == "voltage"
        model = (t.parameters(), a.amplifier_gain, t.diagnostics) if voltage_driven else None
    if not blob:
        raise Gone(f"test {test_uid} has no stored signals (its record had unequal signal lengths)")
    raw = raw_signals(t.test_uid, a.actuator_id, t.sample_rate_hz, blob, model)
    if max_points is not None:
        return JSONResponse(decimated(raw, max_points))
    if format == "npy":
        return Response(
            npy_bytes(raw),
            media_type="application/x-npy",
            headers={"Content-Disposition": f'attachment; filename="{t.test_uid}.npy"'},
        )
    return StreamingResponse(json_chunks(raw), media_type="application/json")

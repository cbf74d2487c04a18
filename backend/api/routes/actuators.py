"""The fleet registry: actuators, their tests, trends (JSON and images) and baselines."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, Query, Response
from sqlalchemy import ColumnElement, func, or_, select
from sqlalchemy.orm import Session, undefer

from backend.api.deps import CurrentReader, SessionDep, SessionsDep, SettingsDep, TrendImagesDep, requires
from backend.api.params import ActuatorIdPath, AnalysisVersionQuery, Offset
from backend.audit import audit
from backend.auth import Principal
from backend.errors import BODY_ERRORS, PROBLEM, require_json
from backend.export import fleet_csv, trend_csv
from backend.services.baselines import current_baseline
from backend.services.health import (
    clock_json,
    effective_thresholds,
    rebaseline,
    refresh_health,
    validate_thresholds,
)
from backend.services.ingest import register_actuator
from backend.services.like_units import reform_baseline, thermal_of, update_fleet_value
from backend.services.lookup import get_actuator
from backend.services.public import actuator_public, baseline_public, forecast_public, test_public
from backend.services.trend import trend_data, trend_json
from backend.trend_images import load_trend
from contract.api.health import ThresholdsPublic, TrendPublic
from contract.api.schemas import (
    ActuatorCreate,
    ActuatorPublic,
    ActuatorsPublic,
    ActuatorUpdate,
    BaselinePublic,
    BaselinesPublic,
    RebaselineRequest,
    SearchText,
    TestsPublic,
)
from contract.api.thermal import MODEL_PATTERN
from contract.errors import Conflict, Forbidden
from db.models import Actuator, Baseline, TestRun

__all__ = ["router"]

router = APIRouter(tags=["actuators"])
SORTS = {
    "actuator_id": Actuator.actuator_id,
    "name": Actuator.name,
    "status": Actuator.status,
    "worst_change_pct": Actuator.worst_change_pct,
    "last_test_at": Actuator.last_test_at,
    "open_alarms": Actuator.open_alarms,
}
STATUS_ORDER = {"alarm": 0, "watch": 1, "unknown": 2, "ok": 3}
Sort = Literal[
    "health",
    "actuator_id", "-actuator_id", "name", "-name", "status", "-status", "worst_change_pct",
    "-worst_change_pct", "last_test_at", "-last_test_at", "open_alarms", "-open_alarms",
]  # fmt: skip
assert set(Sort.__args__) == {"health", *SORTS, *(f"-{k}" for k in SORTS)}  # type: ignore[attr-defined]
JSON_BODY = [Depends(require_json)]
ModelQuery = Annotated[
    str | None,
    Query(
        min_length=1,
        max_length=64,
        pattern=MODEL_PATTERN,
        description="only the actuators of this model (type), as in GET /fleet/models",
        examples=["EMA-L5-24V"],
    ),
]


@router.post(
    "/actuators",
    status_code=201,
    response_model=ActuatorPublic,
    responses={409: PROBLEM, **BODY_ERRORS},
    dependencies=JSON_BODY,
)
def create_actuator(
    body: ActuatorCreate,
    session: SessionDep,
    settings: SettingsDep,
    who: Annotated[Principal, Depends(requires("register_new_actuator"))],
) -> ActuatorPublic:
    """Register an actuator with its constants (and optionally a known Ke/Kt/J, tags, thresholds).

    Gateway keys may register actuators they find (unless EMA_GATEWAY_MAY_REGISTER is off) but,
    like everyone, never change one: an existing id is 409."""
    if who.role == "gateway" and not settings.gateway_may_register:
        raise Forbidden("gateway keys may not register actuators here (EMA_GATEWAY_MAY_REGISTER is off)")
    if session.scalar(select(Actuator.id).where(Actuator.actuator_id == body.actuator_id)) is not None:
        raise Conflict(
            f"actuator {body.actuator_id!r} is already registered; PATCH it to change name, "
            "tags or thresholds",
        )
    thresholds = body.thresholds.to_override() if body.thresholds is not None else None
    if thresholds is not None:
        validate_thresholds(thresholds)
    a = register_actuator(
        session,
        who,
        body.actuator_id,
        body.constants.model_dump(),
        name=body.name,
        known=body.known,
        tags=body.tags,
        thresholds=thresholds,
        model=body.model,
        thermal=body.thermal.model_dump() if body.thermal is not None else None,
    )
    session.commit()
    return actuator_public(session, a)


@router.get("/actuators", response_model=ActuatorsPublic)
def list_actuators(
    session: SessionDep,
    _: CurrentReader,
    status: Annotated[list[Literal["ok", "watch", "alarm", "unknown"]] | None, Query()] = None,
    q: Annotated[SearchText | None, Query(description="search in id and name")] = None,
    model: ModelQuery = None,
    sort: Annotated[
        Sort, Query(description="field, '-' for descending; 'health' puts alarms first")
    ] = "health",
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Offset = 0,
) -> ActuatorsPublic:
    """The fleet, with each actuator's health; filter by status, model, search; sort, paginate."""
    where = _fleet_where(status, q, model)
    count = session.scalar(select(func.count()).select_from(Actuator).where(*where)) or 0
    stmt = select(Actuator).where(*where)
    stmt = stmt.order_by(*_order(sort), Actuator.actuator_id).limit(limit).offset(offset)
    rows = list(session.scalars(stmt))
    latest = _latest_tests(session, rows)
    baselines = _baselines(session, rows)
    data = [actuator_public(session, a, latest.get(a.id), baselines.get(a.id)) for a in rows]
    return ActuatorsPublic(data=data, count=count)


def _fleet_where(status: Sequence[str] | None, q: str | None, model: str | None) -> list[ColumnElement[bool]]:
    where: list[ColumnElement[bool]] = []
    if status:
        where.append(Actuator.status.in_(status))
    if model:
        where.append(Actuator.model == model)
    if q:
        like = f"%{q.lower()}%"
        where.append(or_(func.lower(Actuator.actuator_id).like(like), func.lower(Actuator.name).like(like)))
    return where


@router.get(
    "/fleet.csv",
    tags=["fleet"],
    responses={200: {"content": {"text/csv": {}}}, 422: PROBLEM},
)
def fleet_table_csv(
    session: SessionDep,
    settings: SettingsDep,
    _: CurrentReader,
    status: Annotated[list[Literal["ok", "watch", "alarm", "unknown"]] | None, Query()] = None,
    q: Annotated[SearchText | None, Query(description="search in id and name")] = None,
    model: ModelQuery = None,
    sort: Annotated[Sort, Query(description="as GET /actuators")] = "health",
) -> Response:
    """The fleet table as CSV (every actuator that matches, in the order asked): status, fault,
    blame, worst change [%], last test, counts, time to alarm with its interval [s] or why there
    is none. Units are in the header (and the clock, on a demo's)."""
    fields = (
        Actuator.actuator_id,
        Actuator.name,
        Actuator.status,
        Actuator.fault,
        Actuator.blame,
        Actuator.worst_parameter,
        Actuator.worst_change_pct,
        Actuator.last_test_at,
        Actuator.tests_count,
        Actuator.open_alarms,
        Actuator.time_to_alarm,
    )
    stmt = (
        select(*fields).where(*_fleet_where(status, q, model)).order_by(*_order(sort), Actuator.actuator_id)
    )
    rows = []
    for r in session.execute(stmt):
        f = forecast_public(r.time_to_alarm, r.status)
        tta, fc = f["time_to_alarm"] or {}, f["forecast"] or {}
        signed = None
        if r.worst_change_pct is not None and r.worst_parameter and fc.get("parameter") == r.worst_parameter:
            signed = fc.get("change_pct")
        rows.append(
            (
                r.actuator_id,
                r.name,
                r.status,
                r.fault,
                " ".join(r.blame or []),
                r.worst_parameter,
                signed if signed is not None else r.worst_change_pct,
                r.last_test_at,
                r.tests_count,
                r.open_alarms,
                tta.get("seconds"),
                tta.get("low_s"),
                tta.get("high_s"),
                tta.get("parameter"),
                fc.get("state"),
                fc.get("reason"),
            )
        )
    body = fleet_csv(rows, clock_json(settings))
    return _csv_response(body, "fleet.csv")


def _csv_response(body: str, filename: str) -> Response:
    return Response(
        body,
        media_type="text/csv; charset=utf-8",
        headers={"Content-Disposition": f'attachment; filename="{filename}"'},
    )


def _order(sort: str) -> list[Any]:
    desc = sort.startswith("-")
    key = sort.lstrip("-")
    if key == "health":
        from sqlalchemy import case

        rank = case(STATUS_ORDER, value=Actuator.status, else_=9)
        return [rank, Actuator.worst_change_pct.desc().nulls_last()]
    column = SORTS[key]
    return [column.desc().nulls_last() if desc else column.asc().nulls_last()]


def _latest_tests(session: Session, rows: list[Actuator]) -> dict[int, TestRun]:
    ids = [a.latest_test_id for a in rows if a.latest_test_id is not None]
    if not ids:
        return {}
    # With its assessment (a deferred column): the list gives each actuator's change_pct.
    stmt = select(TestRun).where(TestRun.id.in_(ids)).options(undefer(TestRun.health))
    return {t.actuator_pk: t for t in session.scalars(stmt)}


def _baselines(session: Session, rows: list[Actuator]) -> dict[int, Baseline | None]:
    out: dict[int, Baseline | None] = {a.id: None for a in rows}
    for b in session.scalars(
        select(Baseline)
        .where(Baseline.actuator_pk.in_(list(out)), Baseline.state.in_(("active", "forming")))
        .order_by(Baseline.id)
    ):
        out[b.actuator_pk] = b  # at most one is not superseded (as health_service.current_baseline)
    return out


@router.get("/actuators/{actuator_id}", response_model=ActuatorPublic, responses={404: PROBLEM})
def read_actuator(actuator_id: ActuatorIdPath, session: SessionDep, _: CurrentReader) -> ActuatorPublic:
    """Latest parameters, baseline, status, blame and time-to-alarm of one actuator."""
    return actuator_public(session, get_actuator(session, actuator_id))


@router.patch(
    "/actuators/{actuator_id}",
    response_model=ActuatorPublic,
    responses={404: PROBLEM, **BODY_ERRORS},
    dependencies=JSON_BODY,
)
def update_actuator(
    actuator_id: ActuatorIdPath,
    body: ActuatorUpdate,
    session: SessionDep,
    settings: SettingsDep,
    who: Annotated[Principal, Depends(requires("update_actuator"))],
) -> ActuatorPublic:
    """Change name, tags, per-actuator thresholds, model or temperature coefficients.

    New thresholds re-assess the health; new coefficients (``thermal``, null for the materials')
    re-refer every test with a temperature, re-form the baseline from its tests and re-assess;
    a new model moves the actuator to that model's distribution."""
    a = get_actuator(session, actuator_id)
    changes = body.model_dump(exclude_unset=True)
    if body.thresholds is not None:
        changes["thresholds"] = body.thresholds.to_override()
        validate_thresholds(changes["thresholds"])
    for key, value in changes.items():
        setattr(a, key, value)
    if "thermal" in changes:
        reform_baseline(session, a, current_baseline(session, a))
    if "thresholds" in changes or "thermal" in changes:
        refresh_health(session, a, settings, full="thermal" in changes)
    elif "model" in changes:
        update_fleet_value(session, a)
    audit(session, who, "actuator.update", actuator_id, **changes)
    session.commit()
    return actuator_public(session, a)


@router.get("/actuators/{actuator_id}/tests", response_model=TestsPublic, responses={404: PROBLEM})
def list_tests(
    actuator_id: ActuatorIdPath,
    session: SessionDep,
    _: CurrentReader,
    accepted: bool | None = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Offset = 0,
    analysis_version: AnalysisVersionQuery = None,
) -> TestsPublic:
    """The actuator's tests with their analyses, newest first (refused ones with their reasons);
    ``analysis_version`` keeps only the tests analysed by that version of the method."""
    a = get_actuator(session, actuator_id)
    where: list[ColumnElement[bool]] = [TestRun.actuator_pk == a.id]
    if accepted is not None:
        where.append(TestRun.accepted.is_(accepted))
    if analysis_version is not None:
        where.append(TestRun.analysis_version == analysis_version)
    count = session.scalar(select(func.count()).select_from(TestRun).where(*where)) or 0
    rows = session.scalars(
        select(TestRun)
        .where(*where)
        .order_by(TestRun.started_at.desc(), TestRun.id.desc())
        .limit(limit)
        .offset(offset)
    )
    return TestsPublic(data=[test_public(t, a.actuator_id, thermal=thermal_of(a)) for t in rows], count=count)


@router.get("/actuators/{actuator_id}/trend", response_model=TrendPublic, responses={404: PROBLEM})
def trend(
    actuator_id: ActuatorIdPath,
    session: SessionDep,
    settings: SettingsDep,
    _: CurrentReader,
    limit: Annotated[int, Query(ge=1, le=10000)] = 1000,
    analysis_version: AnalysisVersionQuery = None,
) -> Response:
    """Per-test parameters, % change against the baseline each is compared with, and thresholds.

    Every point says which version of the analysis method made it (``analysis_version``), and
    ``analysis_versions`` counts the points per version: more than one key means the trend mixes
    two methods (run ``ema reanalyze``). ``?analysis_version=`` keeps one version's points only.

    Columnar: ``t`` (ISO times), ``test_uid``, ``baseline_id``, ``status``, and per parameter
    ``value``, ``std``, ``change_pct``, ``std_pct``; plus ``thresholds``, ``baselines``,
    ``forecast`` and ``forecasts`` (as on the actuator) and ``clock`` (as `GET /fleet/clock`)."""
    a = get_actuator(session, actuator_id)
    data = trend_data(session, a, limit, analysis_version=analysis_version)
    data["clock"] = clock_json(settings)
    return Response(trend_json(data), media_type="application/json")


@router.get(
    "/actuators/{actuator_id}/trend.csv", responses={200: {"content": {"text/csv": {}}}, 404: PROBLEM}
)
def trend_table_csv(
    actuator_id: ActuatorIdPath,
    session: SessionDep,
    _: CurrentReader,
    limit: Annotated[int, Query(ge=1, le=100000)] = 100000,
) -> Response:
    """The trend as CSV, one row per test, oldest first: time, test uid, accepted, status,
    baseline, temperature (empty until records carry one), and per parameter value and std [SI],
    change against baseline and its std [%]. Units are in the header."""
    a = get_actuator(session, actuator_id)
    body = trend_csv(trend_data(session, a, limit))
    return _csv_response(body, f"{a.actuator_id}-trend.csv")


_IMAGE_ERRORS: dict[int | str, dict[str, Any]] = {
    404: PROBLEM,
    503: {**PROBLEM, "description": "too many images are being drawn: retry after Retry-After [s]"},
}


@router.get(
    "/actuators/{actuator_id}/trend.svg",
    responses={200: {"content": {"image/svg+xml": {}}}, **_IMAGE_ERRORS},
)
async def trend_svg(
    actuator_id: ActuatorIdPath, images: TrendImagesDep, sessions: SessionsDep, _: CurrentReader
) -> Response:
    """The six parameters as % change against baseline, with watch/alarm bands (paper Figs. 10/11)."""
    # No session is held while the image is drawn (see backend.trend_images).
    svg = await images.image(sessions, actuator_id, "svg", load_trend)
    return Response(svg, media_type="image/svg+xml")


@router.get(
    "/actuators/{actuator_id}/trend.png",
    responses={200: {"content": {"image/png": {}}}, **_IMAGE_ERRORS},
)
async def trend_png(
    actuator_id: ActuatorIdPath, images: TrendImagesDep, sessions: SessionsDep, _: CurrentReader
) -> Response:
    """The same trend plot as a PNG image."""
    return Response(await images.image(sessions, actuator_id, "png", load_trend), media_type="image/png")


@router.get("/actuators/{actuator_id}/baselines", response_model=BaselinesPublic, responses={404: PROBLEM})
def list_baselines(actuator_id: ActuatorIdPath, session: SessionDep, _: CurrentReader) -> BaselinesPublic:
    """The actuator's baselines, newest first: the active one, any forming, and the history."""
    a = get_actuator(session, actuator_id)
    rows = list(
        session.scalars(select(Baseline).where(Baseline.actuator_pk == a.id).order_by(Baseline.id.desc()))
    )
    return BaselinesPublic(data=[baseline_public(b, session) for b in rows], count=len(rows))


@router.post(
    "/actuators/{actuator_id}/baselines",
    status_code=201,
    response_model=BaselinePublic,
    responses={404: PROBLEM, **BODY_ERRORS},
    dependencies=JSON_BODY,
)
def create_baseline(
    actuator_id: ActuatorIdPath,
    body: RebaselineRequest,
    session: SessionDep,
    settings: SettingsDep,
    who: Annotated[Principal, Depends(requires("rebaseline"))],
) -> BaselinePublic:
    """Re-baseline after maintenance: a new baseline forms from the next accepted tests (from
    ``since``, default now). Until it has formed the status is ``unknown`` and open alarms clear."""
    a = get_actuator(session, actuator_id)
    since = body.since or datetime.now(UTC)
    b = rebaseline(session, a, settings, since=since, reason=body.reason, actor=who.name)
    audit(session, who, "baseline.create", actuator_id, reason=body.reason, since=since.isoformat())
    session.commit()
    return baseline_public(b, session)


@router.get("/actuators/{actuator_id}/thresholds", response_model=ThresholdsPublic, responses={404: PROBLEM})
def read_thresholds(actuator_id: ActuatorIdPath, session: SessionDep, _: CurrentReader) -> dict[str, Any]:
    """The thresholds in force for this actuator (defaults, fleet and actuator overrides merged)."""
    return effective_thresholds(session, get_actuator(session, actuator_id))

"""The trend of an actuator's four load parameters from its closed-loop tests: JSON, CSV, PNG."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.responses import Response
from pydantic import BaseModel

from backend.api.deps import CurrentReader, SessionDep
from backend.api.params import ActuatorIdPath
from backend.errors import PROBLEM
from backend.services.lookup import get_actuator
from backend.services.loop_trend import loop_trend_csv, loop_trend_data, loop_trend_png

__all__ = ["LoopTrendPublic", "router"]

router = APIRouter(tags=["loop-tests"])


class LoopTrendPoint(BaseModel):
    """One accepted closed-loop test against the baseline."""

    test_uid: str
    started_at: str
    parameters: dict[str, float]
    std: dict[str, float]
    fit_percent: float | None
    in_baseline: bool
    level: str
    levels: dict[str, str]
    change_pct: dict[str, float]
    u_pct: dict[str, float]
    z: dict[str, float]


class LoopBaselinePublic(BaseModel):
    """Mean and spread of the first accepted loop tests [SI]."""

    parameters: dict[str, float]
    std: dict[str, float]
    n: int


class LoopThresholdsPublic(BaseModel):
    """Watch and alarm thresholds [% of the scale], the baseline size and the Coulomb scale's speed."""

    watch_pct: dict[str, float]
    alarm_pct: dict[str, float]
    n_baseline: int
    v_ref_m_s: float


class LoopTrendPublic(BaseModel):
    """An actuator's load parameters over its accepted closed-loop tests, oldest first."""

    actuator_id: str
    parameters: list[str]
    monitored: list[str]
    units: dict[str, str]
    thresholds: LoopThresholdsPublic
    baseline: LoopBaselinePublic | None
    level: str
    count: int
    points: list[LoopTrendPoint]


@router.get("/actuators/{actuator_id}/loop-trend", response_model=LoopTrendPublic, responses={404: PROBLEM})
def loop_trend(
    actuator_id: ActuatorIdPath,
    session: SessionDep,
    _: CurrentReader,
    limit: Annotated[int, Query(ge=1, le=10000)] = 1000,
) -> LoopTrendPublic:
    """Mass, viscous and Coulomb friction and offset at the load per accepted closed-loop test, with
    the baseline (the first 5), each test's change against it [%], its uncertainty and z, and the
    health level per monitored parameter (CUSUM on the watch and alarm thresholds; the offset is
    trended, not judged). ``level`` is the newest test's (``unknown`` until the baseline exists)."""
    return LoopTrendPublic.model_validate(loop_trend_data(session, get_actuator(session, actuator_id), limit))


@router.get(
    "/actuators/{actuator_id}/loop-trend.csv",
    responses={200: {"content": {"text/csv": {}}}, 404: PROBLEM},
)
def loop_trend_table_csv(actuator_id: ActuatorIdPath, session: SessionDep, _: CurrentReader) -> Response:
    """The loop trend as CSV, one row per accepted test, oldest first; units in the header."""
    a = get_actuator(session, actuator_id)
    body = loop_trend_csv(loop_trend_data(session, a, 100000))
    return Response(
        body,
        media_type="text/csv; charset=utf-8",
        headers={"Content-Disposition": f'attachment; filename="{a.actuator_id}-loop-trend.csv"'},
    )


@router.get(
    "/actuators/{actuator_id}/loop-trend.png",
    responses={200: {"content": {"image/png": {}}}, 404: PROBLEM},
)
def loop_trend_image(actuator_id: ActuatorIdPath, session: SessionDep, _: CurrentReader) -> Response:
    """The four load parameters over time, +/-2 std, the baseline band; watch/alarm in colour."""
    data = loop_trend_data(session, get_actuator(session, actuator_id))
    return Response(loop_trend_png(data), media_type="image/png")

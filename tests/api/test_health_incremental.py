"""The one-step assessment of a new latest test equals walking the whole period again."""

from __future__ import annotations

from sqlalchemy import select

from actuator import health
from actuator.model.params import REFERENCE
from backend.services.health import thresholds_for
from db.models import Actuator, Baseline, TestRun
from tests.api.conftest import Api, make_record


def _stored(api: Api) -> tuple[list[dict[str, object] | None], dict[str, object]]:
    app = api.client.app
    with app.state.sessions() as session:  # type: ignore[attr-defined]
        a = session.scalar(select(Actuator).where(Actuator.actuator_id == "EMA-0001"))
        rows = list(
            session.scalars(
                select(TestRun).where(TestRun.actuator_pk == a.id).order_by(TestRun.started_at, TestRun.id)
            )
        )
        b = session.scalar(select(Baseline).where(Baseline.actuator_pk == a.id, Baseline.state == "active"))
        given = health.Baseline(
            parameters=b.parameters,
            std=b.std,
            n=len(b.test_uids),
            since=b.since.timestamp(),
            test_ids=list(b.test_uids),
        )
        from backend.services.like_units import estimate_of, thermal_of

        estimates = [estimate_of(t, thermal_of(a)) for t in rows]
        series = health.assess_series(estimates, thresholds_for(session, a), given)
        fresh = {p.test_id: p.to_json() for p in series.points}
        stored = [t.health for t in rows]
        expected = [fresh.get(t.test_uid) for t in rows]
        assert a.status == series.status and list(a.blame) == series.blame
        return [s == e for s, e in zip(stored, expected, strict=True)], {"n": len(rows)}  # type: ignore[return-value]


def test_incremental_equals_full_walk_including_a_late_test(api: Api) -> None:
    ramp = [REFERENCE.scaled(D=1.0 + 0.04 * max(0, k - 6)) for k in range(14)]
    order = [*range(11), 12, 13, 11]  # test 11 arrives late (store-and-forward)
    for k in order:
        assert api.upload(make_record(k, params=ramp[k])).status_code == 201
    same, info = _stored(api)
    assert info["n"] == 14
    assert all(same), (
        f"stored health differs from a fresh walk at tests {[k for k, s in enumerate(same) if not s]}"
    )
    status = api.get("/api/v1/actuators/EMA-0001").json()["status"]
    assert status in ("watch", "alarm"), "the ramp reached +28 %"

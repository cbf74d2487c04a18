"""Live loops: a gateway reports which actuators it runs closed loop; the report expires."""

from __future__ import annotations

from datetime import timedelta

from sqlalchemy import update

from db.models import LiveLoop, utcnow
from tests.api.conftest import Api


def put(api: Api, body: object, role: str | None = "gateway") -> object:
    return api.client.put("/api/v1/live-loops", json=body, headers=api.h(role))


def ids(api: Api, **params: str) -> list[str]:
    r = api.get("/api/v1/live-loops", params=params)
    assert r.status_code == 200, r.text
    return [x["actuator_id"] for x in r.json()["data"]]


def test_a_report_replaces_the_last_and_is_read_per_actuator(api: Api) -> None:
    assert ids(api) == []
    r = put(api, {"actuator_ids": ["EMA-0002", "EMA-0001", "EMA-0002"], "ttl_s": 60})
    assert r.status_code == 200, r.text  # type: ignore[attr-defined]
    body = r.json()  # type: ignore[attr-defined]
    assert body["count"] == 2 and [x["actuator_id"] for x in body["data"]] == ["EMA-0002", "EMA-0001"]
    first = body["data"][0]
    held = (first["expires_at"], first["reported_at"])
    assert held[0] > held[1]
    assert ids(api) == ["EMA-0001", "EMA-0002"]
    assert ids(api, actuator_id="EMA-0002") == ["EMA-0002"]
    assert ids(api, actuator_id="EMA-0009") == []
    # the next report of the same gateway replaces it (EMA-0002 handed back to manual)
    assert put(api, {"actuator_ids": ["EMA-0001"]}).status_code == 200  # type: ignore[attr-defined]
    assert ids(api) == ["EMA-0001"]
    assert put(api, {"actuator_ids": []}).status_code == 200  # type: ignore[attr-defined]
    assert ids(api) == []


def test_a_gateway_that_stops_reporting_drops_out(api: Api) -> None:
    put(api, {"actuator_ids": ["EMA-0001"], "ttl_s": 30})
    put(api, {"actuator_ids": ["EMA-0005"]}, role="admin")  # another key: another gateway
    assert ids(api) == ["EMA-0001", "EMA-0005"]
    with api.client.app.state.sessions() as session:  # type: ignore[attr-defined]
        session.execute(
            update(LiveLoop)
            .where(LiveLoop.actuator_id == "EMA-0001")
            .values(expires_at=utcnow() - timedelta(seconds=1))
        )
        session.commit()
    assert ids(api) == ["EMA-0005"]


def test_only_gateways_and_admins_report_and_bad_reports_name_the_field(api: Api) -> None:
    assert put(api, {"actuator_ids": ["EMA-0001"]}, role=None).status_code == 401  # type: ignore[attr-defined]
    for role in ("viewer", "maintainer"):
        r = put(api, {"actuator_ids": ["EMA-0001"]}, role=role)
        assert r.status_code == 403 and f"a {role} key may not report live loops" in r.json()["detail"]  # type: ignore[attr-defined]
    for bad, field in (
        ({"actuator_ids": ["EMA/1"]}, "actuator_ids"),
        ({"actuator_ids": "EMA-0001"}, "actuator_ids"),
        ({"actuator_ids": [], "ttl_s": 1}, "ttl_s"),
        ({"actuator_ids": [], "extra": 1}, "extra"),
        ({}, "actuator_ids"),
    ):
        r = put(api, bad)
        assert r.status_code == 422, (bad, r.text)  # type: ignore[attr-defined]
        assert field in r.text  # type: ignore[attr-defined]
    assert ids(api) == []

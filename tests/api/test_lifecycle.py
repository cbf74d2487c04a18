"""The whole life of an actuator through the API, on SQLite and PostgreSQL.

Register, baseline from the first five tests, healthy tests, a friction fault that raises an
alarm blaming D, acknowledgement, re-baseline after maintenance that clears it, healthy again.
"""

from __future__ import annotations

from actuator.model.params import REFERENCE
from tests.api.conftest import CONSTANTS, Api, ApiWith, make_record


def test_actuator_lifecycle(api: Api) -> None:
    r = api.post(
        "/api/v1/actuators",
        {
            "actuator_id": "EMA-0001",
            "name": "left aileron",
            "constants": CONSTANTS,
            "tags": {"aircraft": "G-ABCD"},
        },
    )
    assert r.status_code == 201, r.text
    assert r.json()["status"] == "unknown" and r.json()["baseline"] is None

    for seed in range(5):
        assert api.upload(make_record(seed)).status_code == 201
    a = api.get("/api/v1/actuators/EMA-0001").json()
    assert a["status"] == "ok"
    assert a["baseline"]["state"] == "active" and len(a["baseline"]["tests"]) == 5
    # The baseline is the mean of five estimates of the true plant: within 1 % of the truth.
    for k in ("R", "L", "D", "J", "Kt", "Ke"):
        assert abs(a["baseline"]["parameters"][k] / getattr(REFERENCE, k) - 1) < 0.01, k
    assert a["latest"]["accepted"] is True

    healthy = api.upload(make_record(5)).json()
    assert healthy["status"] == "ok"
    assert abs(healthy["health"]["parameters"]["D"]["change_pct"]) < 2.0

    worn = REFERENCE.scaled(D=1.3)  # +30 % friction: beyond the 20 % alarm threshold
    for seed in (6, 7):
        r = api.upload(make_record(seed, params=worn))
        assert r.status_code == 201
    a = api.get("/api/v1/actuators/EMA-0001").json()
    assert a["status"] == "alarm"
    assert a["blame"] == ["D"] and a["fault"] == "friction"
    assert 25.0 < a["worst_change_pct"] < 35.0 and a["worst_parameter"] == "D"
    alarms = api.get("/api/v1/alarms", params={"actuator_id": "EMA-0001"}).json()
    assert alarms["count"] == 1, "one alarm per actuator and cause, updated rather than duplicated"
    alarm = alarms["data"][0]
    assert alarm["state"] == "active_unacknowledged" and alarm["severity"] == "alarm"
    assert alarm["parameters"] == ["D"] and alarm["cause"] == "friction"

    assert (
        api.post(f"/api/v1/alarms/{alarm['alarm_id']}/ack", {"comment": "x"}, role="viewer").status_code
        == 403
    )
    assert api.post(f"/api/v1/alarms/{alarm['alarm_id']}/ack", {"comment": ""}).status_code == 422
    r = api.post(f"/api/v1/alarms/{alarm['alarm_id']}/ack", {"comment": "brake inspection booked"})
    assert r.status_code == 200, r.text
    acked = r.json()
    assert acked["state"] == "active_acknowledged" and acked["comment"] == "brake inspection booked"
    assert acked["acknowledged_by"].startswith("maintainer key")
    assert api.post(f"/api/v1/alarms/{alarm['alarm_id']}/ack", {"comment": "again"}).status_code == 409

    r = api.post(
        "/api/v1/actuators/EMA-0001/baselines", {"reason": "brake adjusted", "since": "2026-01-09T00:00:00Z"}
    )
    assert r.status_code == 201, r.text
    assert r.json()["state"] == "forming"
    a = api.get("/api/v1/actuators/EMA-0001").json()
    assert a["status"] == "unknown" and a["open_alarms"] == 0
    cleared = api.get(f"/api/v1/alarms/{alarm['alarm_id']}").json()
    assert cleared["state"] == "cleared" and cleared["cleared_at"] is not None
    history = [e["kind"] for e in api.get(f"/api/v1/alarms/{alarm['alarm_id']}/history").json()]
    assert history[0] == "raised" and "acknowledged" in history and history[-1] == "returned_to_normal"

    # After maintenance the actuator is the worn one: the new baseline is its new normal.
    for seed in range(8, 13):
        assert api.upload(make_record(seed, params=worn)).status_code == 201
    a = api.get("/api/v1/actuators/EMA-0001").json()
    assert a["status"] == "ok" and a["baseline"]["state"] == "active"
    assert abs(a["baseline"]["parameters"]["D"] / worn.D - 1) < 0.01
    baselines = api.get("/api/v1/actuators/EMA-0001/baselines").json()
    assert [b["state"] for b in baselines["data"]] == ["active", "superseded"]

    trend = api.get("/api/v1/actuators/EMA-0001/trend").json()
    assert len(trend["t"]) == 13
    d = trend["parameters"]["D"]["change_pct"]
    assert all(abs(c) < 2.0 for c in d[:6]) and all(25.0 < c < 35.0 for c in d[6:8])
    assert len(set(trend["baseline_id"])) == 2, "every trend point says which baseline it is compared with"

    tests = api.get("/api/v1/actuators/EMA-0001/tests", params={"limit": 3}).json()
    assert tests["count"] == 13 and len(tests["data"]) == 3
    times = [t["started_at"] for t in tests["data"]]
    assert times == sorted(times, reverse=True), "newest first"

    audit = api.get("/api/v1/audit", role="admin").json()
    actions = {e["action"] for e in audit["data"]}
    assert {"actuator.register", "test.upload", "alarm.ack", "baseline.create"} <= actions
    assert api.get("/api/v1/audit", role="viewer").status_code == 403


def test_winding_fault_blames_r_and_l(api: Api) -> None:
    for seed in range(5):
        api.upload(make_record(100 + seed, actuator_id="EMA-0002"))
    bad = REFERENCE.scaled(L=1.2, R=1.13)
    api.upload(make_record(105, actuator_id="EMA-0002", params=bad))
    a = api.get("/api/v1/actuators/EMA-0002").json()
    assert a["status"] == "alarm"
    assert set(a["blame"]) == {"R", "L"} and a["fault"] == "winding"


def test_fleet_list_summary_and_filters(api: Api) -> None:
    for n in range(3):
        for seed in range(5):
            api.upload(make_record(200 + 10 * n + seed, actuator_id=f"EMA-10{n}"))
    api.upload(make_record(299, actuator_id="EMA-102", params=REFERENCE.scaled(D=1.5)))
    page = api.get("/api/v1/actuators", params={"limit": 2}).json()
    assert page["count"] == 3 and len(page["data"]) == 2
    assert page["data"][0]["actuator_id"] == "EMA-102", "the default order puts alarms first"
    only_ok = api.get("/api/v1/actuators", params={"status": "ok"}).json()
    assert {a["actuator_id"] for a in only_ok["data"]} == {"EMA-100", "EMA-101"}
    found = api.get("/api/v1/actuators", params={"q": "ema-101"}).json()
    assert [a["actuator_id"] for a in found["data"]] == ["EMA-101"]
    by_id = api.get("/api/v1/actuators", params={"sort": "-actuator_id"}).json()
    assert [a["actuator_id"] for a in by_id["data"]] == ["EMA-102", "EMA-101", "EMA-100"]
    assert api.get("/api/v1/actuators", params={"sort": "colour"}).status_code == 422
    summary = api.get("/api/v1/fleet/summary").json()
    assert summary["by_status"] == {"ok": 2, "watch": 0, "alarm": 1, "unknown": 0}
    assert [a["actuator_id"] for a in summary["worst"]] == ["EMA-102"]


def test_thresholds_per_actuator_and_fleet(api: Api) -> None:
    for seed in range(5):
        api.upload(make_record(300 + seed, actuator_id="EMA-0003"))
    api.upload(make_record(305, actuator_id="EMA-0003", params=REFERENCE.scaled(D=1.3)))
    assert api.get("/api/v1/actuators/EMA-0003").json()["status"] == "alarm"
    r = api.client.patch(
        "/api/v1/actuators/EMA-0003",
        json={"thresholds": {"watch_pct": {"D": 40.0}, "alarm_pct": {"D": 60.0}}},
        headers=api.h("maintainer"),
    )
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "ok", "re-assessed with the looser thresholds"
    bad = api.client.patch(
        "/api/v1/actuators/EMA-0003",
        json={"thresholds": {"watch_pct": {"Q": 1.0}}},
        headers=api.h("maintainer"),
    )
    assert bad.status_code == 422 and "Q" in bad.json()["detail"]
    assert (
        api.client.put(
            "/api/v1/fleet/thresholds", json={"watch_pct": {"R": 4.0}}, headers=api.h("maintainer")
        ).status_code
        == 403
    )
    r = api.client.put("/api/v1/fleet/thresholds", json={"watch_pct": {"R": 4.0}}, headers=api.h("admin"))
    assert r.status_code == 200 and r.json()["watch_pct"]["R"] == 4.0
    eff = api.get("/api/v1/actuators/EMA-0003/thresholds").json()
    assert eff["watch_pct"]["R"] == 4.0 and eff["watch_pct"]["D"] == 40.0


def test_trend_images(api: Api) -> None:
    for seed in range(5):
        api.upload(make_record(400 + seed, actuator_id="EMA-0004"))
    api.upload(make_record(405, actuator_id="EMA-0004", params=REFERENCE.scaled(D=1.25)))
    svg = api.get("/api/v1/actuators/EMA-0004/trend.svg")
    assert svg.status_code == 200 and svg.headers["content-type"].startswith("image/svg+xml")
    import xml.etree.ElementTree as ET

    root = ET.fromstring(svg.content)
    assert root.tag.endswith("svg")
    assert b"EMA-0004" in svg.content
    png = api.get("/api/v1/actuators/EMA-0004/trend.png")
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n" and len(png.content) > 10_000
    assert api.get("/api/v1/actuators/NOPE/trend.png").status_code == 404


def test_alarm_returns_to_normal_before_acknowledgement(api: Api) -> None:
    for seed in range(5):
        api.upload(make_record(500 + seed, actuator_id="EMA-0005"))
    worn = REFERENCE.scaled(D=1.3)
    api.upload(make_record(505, actuator_id="EMA-0005", params=worn))
    alarm = api.get("/api/v1/alarms", params={"actuator_id": "EMA-0005"}).json()["data"][0]
    assert alarm["state"] == "active_unacknowledged"
    for seed in range(506, 509):  # the fault goes away (a sticking brake freed itself)
        api.upload(make_record(seed, actuator_id="EMA-0005"))
    a = api.get("/api/v1/actuators/EMA-0005").json()
    assert a["status"] == "ok"
    alarm = api.get(f"/api/v1/alarms/{alarm['alarm_id']}").json()
    assert alarm["state"] == "cleared_unacknowledged", "it stays open until someone acknowledges it"
    assert a["open_alarms"] == 1
    assert api.get("/api/v1/alarms", params={"open": True}).json()["count"] == 1
    r = api.post(f"/api/v1/alarms/{alarm['alarm_id']}/ack", {"comment": "brake freed, monitoring"})
    assert r.json()["state"] == "cleared"
    assert api.get("/api/v1/actuators/EMA-0005").json()["open_alarms"] == 0
    # The fault comes back: a new alarm, the closed one stays history.
    api.upload(make_record(509, actuator_id="EMA-0005", params=worn))
    alarms = api.get("/api/v1/alarms", params={"actuator_id": "EMA-0005"}).json()
    assert alarms["count"] == 2 and alarms["data"][0]["state"] == "active_unacknowledged"


def test_the_summary_reports_a_history_load_until_its_tests_are_stored(api_with: ApiWith) -> None:
    with api_with() as api:  # no load announced: never any progress
        api.upload(make_record(400, actuator_id="EMA-0004"))
        assert api.get("/api/v1/fleet/summary").json()["seeding"] is None
    with api_with(seeding_total=4) as api:  # the same database, 4 tests expected in all
        assert api.get("/api/v1/fleet/summary").json()["seeding"] == {"done": 1, "total": 4}
        api.upload(make_record(401, actuator_id="EMA-0004"))
        again = make_record(401, actuator_id="EMA-0004")
        assert api.upload(again).status_code == 200  # a repeated upload stores nothing
        api.upload(make_record(402, actuator_id="EMA-0005"))
        assert api.get("/api/v1/fleet/summary").json()["seeding"] == {"done": 3, "total": 4}
        api.upload(make_record(403, actuator_id="EMA-0005"))
        assert api.get("/api/v1/fleet/summary").json()["seeding"] is None  # all stored: done

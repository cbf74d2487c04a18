"""On-demand tests: maintainer asks, one gateway claims, completes; roles enforced."""

from __future__ import annotations

from tests.api.conftest import CONSTANTS, Api


def test_request_claim_complete(api: Api) -> None:
    api.post("/api/v1/actuators", {"actuator_id": "EMA-0001", "constants": CONSTANTS})
    assert api.post("/api/v1/actuators/EMA-0001/test-requests", role="viewer").status_code == 403
    assert api.post("/api/v1/actuators/NOPE/test-requests").status_code == 404
    r = api.post("/api/v1/actuators/EMA-0001/test-requests")
    assert r.status_code == 201 and r.json()["state"] == "pending"
    rid = r.json()["request_id"]
    pending = api.get("/api/v1/test-requests", role="gateway", params={"state": "pending"}).json()
    assert [p["request_id"] for p in pending["data"]] == [rid]
    assert api.get("/api/v1/test-requests", role="viewer").status_code == 403
    claimed = api.post(f"/api/v1/test-requests/{rid}/claim", role="gateway")
    assert claimed.status_code == 200 and claimed.json()["state"] == "running"
    assert api.post(f"/api/v1/test-requests/{rid}/claim", role="gateway").status_code == 409, (
        "claimed once only"
    )
    assert api.post(f"/api/v1/test-requests/{rid}/complete", {"ok": True}, role="gateway").status_code == 422
    uid = "00000000-0000-4000-8000-000000000001"
    done = api.post(f"/api/v1/test-requests/{rid}/complete", {"ok": True, "test_uid": uid}, role="gateway")
    assert done.status_code == 200 and done.json()["state"] == "done" and done.json()["test_uid"] == uid
    again = api.post(f"/api/v1/test-requests/{rid}/complete", {"ok": False, "detail": "x"}, role="gateway")
    assert again.status_code == 409
    assert api.get("/api/v1/test-requests", role="gateway", params={"state": "pending"}).json()["count"] == 0


def test_failed_request_keeps_its_reason(api: Api) -> None:
    api.post("/api/v1/actuators", {"actuator_id": "EMA-0002", "constants": CONSTANTS})
    rid = api.post("/api/v1/actuators/EMA-0002/test-requests").json()["request_id"]
    api.post(f"/api/v1/test-requests/{rid}/claim", role="gateway")
    r = api.post(
        f"/api/v1/test-requests/{rid}/complete", {"ok": False, "detail": "node went silent"}, role="gateway"
    )
    assert r.json()["state"] == "failed" and r.json()["detail"] == "node went silent"


def test_a_claim_left_running_goes_back_to_pending(api: Api) -> None:
    from datetime import timedelta

    from sqlalchemy import update

    from db.models import TestRequest, utcnow

    api.post("/api/v1/actuators", {"actuator_id": "EMA-0003", "constants": CONSTANTS})
    rid = api.post("/api/v1/actuators/EMA-0003/test-requests").json()["request_id"]
    api.post(f"/api/v1/test-requests/{rid}/claim", role="gateway")
    assert api.get("/api/v1/test-requests", role="gateway", params={"state": "pending"}).json()["count"] == 0
    with api.client.app.state.sessions() as session:  # type: ignore[attr-defined]
        session.execute(update(TestRequest).values(claimed_at=utcnow() - timedelta(minutes=11)))
        session.commit()
    pending = api.get("/api/v1/test-requests", role="gateway", params={"state": "pending"}).json()
    assert [p["request_id"] for p in pending["data"]] == [rid], "its gateway died: another may take it"
    assert api.post(f"/api/v1/test-requests/{rid}/claim", role="gateway").status_code == 200


def test_a_closed_loop_request_is_claimed_only_by_a_gateway_that_runs_that_kind(api: Api) -> None:
    api.post("/api/v1/actuators", {"actuator_id": "EMA-0004", "constants": CONSTANTS})
    plain = api.post("/api/v1/actuators/EMA-0004/test-requests").json()
    assert plain["kind"] == "test", "without a kind: a perturbation test, as before"
    r = api.post("/api/v1/actuators/EMA-0004/test-requests", params={"kind": "loop"})
    assert r.status_code == 201 and r.json()["kind"] == "loop" and r.json()["state"] == "pending"
    rid = r.json()["request_id"]
    assert api.post("/api/v1/actuators/EMA-0004/test-requests", params={"kind": "open"}).status_code == 422
    listed = api.get("/api/v1/test-requests", role="gateway", params={"state": "pending"}).json()
    assert [(p["request_id"], p["kind"]) for p in listed["data"]] == [
        (plain["request_id"], "test"),
        (rid, "loop"),
    ]
    loops = api.get("/api/v1/test-requests", role="gateway", params={"kind": "loop"}).json()
    assert [p["request_id"] for p in loops["data"]] == [rid] and loops["count"] == 1
    # a gateway that knows only perturbation tests (no kind on its claim) cannot take it
    refused = api.post(f"/api/v1/test-requests/{rid}/claim", role="gateway")
    assert refused.status_code == 409 and "'loop'" in refused.json()["detail"]
    state = api.get("/api/v1/test-requests", role="gateway", params={"kind": "loop"}).json()["data"][0]
    assert state["state"] == "pending", "a refused claim leaves the request for another gateway"
    claimed = api.client.post(
        f"/api/v1/test-requests/{rid}/claim",
        params=[("kind", "test"), ("kind", "loop")],
        headers=api.h("gateway"),
    )
    assert claimed.status_code == 200 and claimed.json()["state"] == "running"
    uid = "00000000-0000-4000-8000-000000000002"
    done = api.post(f"/api/v1/test-requests/{rid}/complete", {"ok": True, "test_uid": uid}, role="gateway")
    assert done.status_code == 200 and (done.json()["state"], done.json()["kind"]) == ("done", "loop")

"""GET /api/v1/roles: the role table the dashboard shows actions by, and the typed answers.

Oracle: what the server really allows each role (a request per role) and the keys it hands out.
"""

from __future__ import annotations

from tests.api.conftest import Api, make_record


def test_roles_say_what_the_server_allows(api: Api) -> None:
    assert api.get("/api/v1/roles", role=None).status_code == 401  # a read like any other
    r = api.get("/api/v1/roles", role="viewer")
    assert r.status_code == 200
    roles = {x["role"]: x for x in r.json()["data"]}
    assert set(roles) == {"viewer", "maintainer", "gateway", "admin"} and r.json()["count"] == 4
    for role, key in api.keys.items():  # every key the server made begins with its role's prefix
        assert key.startswith(roles[role]["key_prefix"])
    assert "ack_alarm" in roles["maintainer"]["may"] and roles["viewer"]["may"] == []
    # The table matches the server's decisions: fleet settings are the admin's alone.
    for role, entry in roles.items():
        answer = api.client.put("/api/v1/fleet/thresholds", json={"cusum_h": 5.0}, headers=api.h(role))
        assert (answer.status_code == 200) == ("fleet_settings" in entry["may"]), role


def test_thresholds_and_trend_answer_their_schemas(api: Api) -> None:
    assert api.upload(make_record(seed=1)).status_code in (200, 201)
    th = api.get("/api/v1/actuators/EMA-0001/thresholds").json()
    assert set(th) == {
        "watch_pct", "alarm_pct", "n_baseline", "cusum_k", "cusum_h",
        "trend_window", "trend_min_tests", "trend_confidence",
    }  # fmt: skip
    assert th == api.get("/api/v1/fleet/thresholds").json()  # no actuator override
    spec = api.get("/openapi.json", role=None).json()
    ok = spec["paths"]["/api/v1/actuators/{actuator_id}/trend"]["get"]["responses"]["200"]
    assert ok["content"]["application/json"]["schema"] == {"$ref": "#/components/schemas/TrendPublic"}
    trend = api.get("/api/v1/actuators/EMA-0001/trend").json()
    assert set(spec["components"]["schemas"]["TrendPublic"]["required"]) <= set(trend)


def test_whoami_tells_the_role_of_the_presented_key(api: Api) -> None:
    """Oracle: the role each key was created with, and the role table's ``may`` for it."""
    roles = {x["role"]: x["may"] for x in api.get("/api/v1/roles").json()["data"]}
    for role in api.keys:
        r = api.get("/api/v1/auth/whoami", role=role)
        assert r.status_code == 200, r.text
        me = r.json()
        assert me["role"] == role and me["may"] == roles[role]
        assert me["name"] and api.keys[role][7:] not in me["name"]  # never any of the secret
    assert api.get("/api/v1/auth/whoami", role=None).status_code == 401  # a read like any other
    bad = api.client.get("/api/v1/auth/whoami", headers={"Authorization": "Bearer ema_ma_nosuchkey"})
    assert bad.status_code == 401 and "unknown or revoked" in bad.json()["detail"]

"""``POST /api/v1/loop-tests`` (ema.loop/1) and the trend of the four load parameters, on SQLite and
PostgreSQL. Oracles: the simulation's truth, the idempotency rules of test uploads, and an
unchanged database after a malformed or conflicting upload."""

from __future__ import annotations

import json
from functools import cache
from typing import Any

from actuator.control.loop_experiment import run_loop_experiment
from actuator.identification.records import loop_record
from tests.api.conftest import CONSTANTS, Api


@cache
def _record(seed: int) -> str:
    rec = run_loop_experiment(seed=seed, current_loop_hz=None)
    data = loop_record(rec.demand, rec.x, rec.rate_hz, rec.force_per_unit, x_ref=rec.x_ref)
    data["started_at"] = f"2026-01-{seed + 1:02d}T00:00:00Z"
    return json.dumps({**data, "truth": rec.truth})


def _body(seed: int) -> tuple[dict[str, Any], dict[str, float]]:
    data = json.loads(_record(seed))
    return data, data.pop("truth")


def _upload(api: Api, body: Any, role: str = "gateway") -> Any:
    content = body if isinstance(body, str) else json.dumps(body)
    return api.client.post(
        "/api/v1/loop-tests", content=content, headers={**api.h(role), "Content-Type": "application/json"}
    )


def _register(api: Api) -> None:
    assert (
        api.post("/api/v1/actuators", {"actuator_id": "EMA-0001", "constants": CONSTANTS}).status_code == 201
    )


def test_upload_identifies_and_is_idempotent(api: Api) -> None:
    _register(api)
    body, truth = _body(1)
    r = _upload(api, body)
    assert r.status_code == 201, r.text
    out = r.json()
    assert out["accepted"] and out["actuator_id"] == "EMA-0001"
    for k, v in truth.items():
        assert abs(out["parameters"][k] - v) <= 4 * out["std"][k], k
    again = _upload(api, body)
    assert again.status_code == 200 and again.json() == out
    listed = api.get("/api/v1/actuators/EMA-0001/loop-tests").json()
    assert listed["count"] == 1
    assert api.get(f"/api/v1/loop-tests/{body['test_uid']}").json()["parameters"] == out["parameters"]


def test_trend_is_newest_first(api: Api) -> None:
    _register(api)
    for seed in (1, 2):
        assert _upload(api, _body(seed)[0]).status_code == 201
    listed = api.get("/api/v1/actuators/EMA-0001/loop-tests").json()
    assert listed["count"] == 2
    assert [t["started_at"][:10] for t in listed["data"]] == ["2026-01-03", "2026-01-02"]
    assert all(
        set(t["parameters"]) == {"mass_kg", "viscous_Ns_per_m", "coulomb_N", "offset_N"}
        for t in listed["data"]
    )


def test_conflicts_and_bad_bodies_store_nothing(api: Api) -> None:
    _register(api)
    body, _ = _body(1)
    assert _upload(api, body).status_code == 201
    other = dict(body, sample_rate_hz=999.0)
    r = _upload(api, other)
    assert r.status_code == 409 and "already used" in r.json()["detail"]
    bad = _upload(api, '{"schema": "ema.loop/1", "x": NaN}')
    assert bad.status_code == 422 and "strict JSON" in bad.json()["detail"]
    wrong = _upload(api, {"schema": "ema.loop/1"})
    assert wrong.status_code == 422 and "test_uid" in wrong.json()["detail"]
    assert api.get("/api/v1/actuators/EMA-0001/loop-tests").json()["count"] == 1


def test_refused_record_is_stored_with_reasons_and_unknown_actuator_is_404(api: Api) -> None:
    body, _ = _body(1)
    r = _upload(api, body)
    assert r.status_code == 404 and "not registered" in r.json()["detail"]
    _register(api)
    flat = loop_record([0.2] * 3000, [0.0] * 3000, 1000.0, 10.0)
    r = _upload(api, flat)
    assert r.status_code == 201
    out = r.json()
    assert out["accepted"] is False and out["parameters"] == {}
    assert any("the demand is constant" in reason for reason in out["reasons"])


def test_uploading_needs_a_gateway_or_maintainer_key(api: Api) -> None:
    _register(api)
    assert _upload(api, _body(1)[0], role="viewer").status_code == 403

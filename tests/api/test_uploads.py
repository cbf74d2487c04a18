"""Uploads: idempotency, every error path, raw data and retention, on SQLite and PostgreSQL."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.api.conftest import CONSTANTS, Api, ApiWith, make_record


def _count_tests(api: Api, actuator_id: str = "EMA-0001") -> int:
    return int(api.get(f"/api/v1/actuators/{actuator_id}/tests").json()["count"])


def test_repeated_upload_is_idempotent(api: Api) -> None:
    rec = make_record(1)
    first = api.upload(rec)
    assert first.status_code == 201
    again = api.upload(rec)
    assert again.status_code == 200
    assert again.json() == first.json()
    assert _count_tests(api) == 1


def test_different_record_with_a_used_uid_is_409_and_changes_nothing(api: Api) -> None:
    rec = make_record(1)
    api.upload(rec)
    other = make_record(2)
    other["test_uid"] = rec["test_uid"]
    r = api.upload(other)
    assert r.status_code == 409
    assert r.headers["content-type"].startswith("application/problem+json")
    assert "already used" in r.json()["detail"]
    assert _count_tests(api) == 1


def test_unknown_actuator_is_404_with_a_hint_unless_a_gateway_registers_it(api: Api) -> None:
    r = api.upload(make_record(1, actuator_id="EMA-NEW"), role="maintainer")
    assert r.status_code == 404
    assert "POST /api/v1/actuators" in r.json()["detail"]
    r = api.upload(make_record(1, actuator_id="EMA-NEW"), role="gateway")
    assert r.status_code == 201
    a = api.get("/api/v1/actuators/EMA-NEW").json()
    assert a["constants"] == CONSTANTS


def test_gateway_auto_registration_can_be_switched_off(api_with: ApiWith) -> None:
    with api_with(gateway_may_register=False) as api:
        assert api.upload(make_record(1)).status_code == 404


def test_constants_that_contradict_the_registry_are_409(api: Api) -> None:
    api.post("/api/v1/actuators", {"actuator_id": "EMA-0001", "constants": {**CONSTANTS, "gear_ratio": 12.0}})
    r = api.upload(make_record(1))
    assert r.status_code == 409 and "gear_ratio" in r.json()["detail"]
    assert _count_tests(api) == 0


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda r: r.pop("actuator_id"), "actuator_id"),
        (lambda r: r["signals"].pop("u"), "signals.u"),
        (lambda r: r.update(test_uid="not-a-uuid"), "test_uid"),
        (lambda r: r.update(schema="ema.test/0"), "schema"),
        (lambda r: r["constants"].update(gear_ratio=-1), "constants.gear_ratio"),
    ],
)
def test_malformed_record_is_422_naming_the_field(api: Api, mutate: object, field: str) -> None:
    rec = make_record(1)
    mutate(rec)  # type: ignore[operator]
    r = api.upload(rec)
    assert r.status_code == 422
    body = r.json()
    assert body["status"] == 422 and body["title"] and field in body["detail"]
    assert api.get("/api/v1/actuators").json()["count"] == 0, "nothing half-written"


def test_body_that_is_not_json_is_422(api: Api) -> None:
    headers = {**api.h("gateway"), "Content-Type": "application/json"}
    r = api.client.post("/api/v1/tests", content=b"{not json", headers=headers)
    assert r.status_code == 422 and "not JSON" in r.json()["detail"]


def test_oversized_body_is_413(api_with: ApiWith) -> None:
    with api_with(max_body_bytes=10_000) as api:
        r = api.upload(make_record(1))
        assert r.status_code == 413
        assert "10000 bytes" in r.json()["detail"]


def test_refused_record_is_stored_with_its_reasons(api: Api) -> None:
    rec = make_record(1)
    rec["signals"]["u"] = [0.0] * len(rec["signals"]["u"])
    r = api.upload(rec)
    assert r.status_code == 201
    analysis = r.json()["analysis"]
    assert analysis["accepted"] is False and analysis["parameters"] == {}
    assert any("no excitation" in reason for reason in analysis["reasons"])
    refused = api.get("/api/v1/actuators/EMA-0001/tests", params={"accepted": False}).json()
    assert refused["count"] == 1


def test_raw_signals_and_model_output_round_trip(api: Api) -> None:
    rec = make_record(3)
    r = api.upload(rec)
    stored = r.json()["stored_bytes"]
    assert 0 < stored < 0.25 * len(json.dumps(rec)), "float32 + compression: well under the JSON size"
    raw = api.get(f"/api/v1/tests/{rec['test_uid']}/raw").json()
    for k in ("u", "i", "w", "x"):
        sent = np.asarray(rec["signals"][k])
        assert np.allclose(raw[k], sent, rtol=1e-6, atol=1e-6 * np.max(np.abs(sent))), k
    assert len(raw["t"]) == len(rec["signals"]["u"]) and raw["t"][1] == pytest.approx(1e-3)
    # The model output explains the data to the noise: residual std close to the sensor noise.
    assert np.std(np.asarray(raw["i"]) - raw["model_i"]) == pytest.approx(0.05, rel=0.1)
    assert np.std(np.asarray(raw["w"]) - raw["model_w"]) == pytest.approx(1.0, rel=0.1)


def test_retention_drops_raw_data_but_keeps_analyses(api_with: ApiWith) -> None:
    with api_with(retention_last_n=2) as api:
        recs = [make_record(s) for s in range(4)]
        for rec in recs:
            assert api.upload(rec).status_code == 201
        codes = [api.get(f"/api/v1/tests/{rec['test_uid']}/raw").status_code for rec in recs]
        assert codes == [410, 410, 200, 200]
        assert "retention" in api.get(f"/api/v1/tests/{recs[0]['test_uid']}/raw").json()["detail"]
        kept = api.get(f"/api/v1/tests/{recs[0]['test_uid']}").json()
        assert kept["analysis"]["accepted"] is True and kept["raw_available"] is False


def test_unknown_test_and_alarm_are_404(api: Api) -> None:
    assert api.get("/api/v1/tests/00000000-0000-0000-0000-000000000000").status_code == 404
    assert api.get("/api/v1/alarms/999").status_code == 404
    assert api.get("/api/v1/actuators/NOPE").status_code == 404


def test_retention_by_age(api_with: ApiWith) -> None:
    from datetime import timedelta

    from sqlalchemy import update

    from db.models import TestRun, utcnow

    with api_with(retention_days=30) as api:
        old, new = make_record(1), make_record(2)
        api.upload(old)
        with api.client.app.state.sessions() as session:  # type: ignore[attr-defined]
            # Pretend the first upload is 40 days old.
            stamp = utcnow() - timedelta(days=40)
            session.execute(
                update(TestRun).where(TestRun.test_uid == old["test_uid"]).values(received_at=stamp)
            )
            session.commit()
        api.upload(new)
        assert api.get(f"/api/v1/tests/{old['test_uid']}/raw").status_code == 410
        assert api.get(f"/api/v1/tests/{new['test_uid']}/raw").status_code == 200
        assert api.get(f"/api/v1/tests/{old['test_uid']}").json()["analysis"]["accepted"]

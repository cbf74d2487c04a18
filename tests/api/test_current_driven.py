"""Current-driven tests (CiA 402 drives in cyclic synchronous torque) through the API.

Oracle: the simulated plant's true parameters (the records come from `make_current_record`, a
simulated drive with its own current loop and the reference sensor noise) and a friction fault
injected in it. A current-driven test has D and J (and the drive's rated Kt, Coulomb friction
and constant torque, outside the health assessment); R, L and Ke are absent, never zero.
"""

from __future__ import annotations

import math

import pytest

from actuator.model.params import REFERENCE
from tests.api.conftest import Api, make_current_record, make_record

ABSENT = ("R", "L", "Ke")


def test_a_current_driven_record_is_stored_with_its_mechanical_parameters(api: Api) -> None:
    r = api.upload(make_current_record(0))
    assert r.status_code == 201, r.text
    analysis = r.json()["analysis"]
    assert analysis["accepted"] is True, analysis["reasons"]
    assert analysis["input"] == "current" and analysis["health_parameters"] == ["D", "J"]
    assert set(analysis["not_identified"]) == set(ABSENT)
    assert all("current-driven" in why for why in analysis["not_identified"].values())
    p, s = analysis["parameters"], analysis["std"]
    assert set(p) == {"D", "J", "Kt", "coulomb_Nm", "offset_Nm"} and set(s) == set(p)
    # J and D of the true plant within 2 % (the current loop's bias on J is 0.8 %, docs/gateway.md)
    assert p["J"] == pytest.approx(REFERENCE.J, rel=0.02) and p["D"] == pytest.approx(REFERENCE.D, rel=0.02)
    assert p["Kt"] == REFERENCE.Kt and s["Kt"] == 0.0  # the drive's rated value, as given
    assert set(analysis["fit_percent"]) == {"position", "overall"}
    assert analysis["fit_percent"]["overall"] > 90.0
    again = api.get(f"/api/v1/tests/{r.json()['test_uid']}").json()["analysis"]
    assert again == analysis


def test_the_trend_of_current_driven_tests_has_d_and_j_and_no_r_l_ke(api: Api) -> None:
    for seed in range(6):
        assert api.upload(make_current_record(seed)).status_code == 201
    a = api.get("/api/v1/actuators/EMA-0001").json()
    assert a["status"] == "ok" and a["baseline"]["state"] == "active"
    assert set(a["baseline"]["parameters"]) == {"D", "J"}
    assert a["latest"]["health_parameters"] == ["D", "J"]
    trend = api.get("/api/v1/actuators/EMA-0001/trend").json()
    for k in ("D", "J"):
        values = trend["parameters"][k]["value"]
        assert all(v == pytest.approx(getattr(REFERENCE, k), rel=0.02) for v in values), k
        assert trend["parameters"][k]["change_pct"][-1] is not None
    for k in (*ABSENT, "Kt"):  # null, not zero
        assert trend["parameters"][k]["value"] == [None] * 6, k
        assert trend["parameters"][k]["change_pct"] == [None] * 6, k
    # the exports and pictures of the trend take the absent columns: empty cells, no line
    csv = api.get("/api/v1/actuators/EMA-0001/trend.csv")
    assert csv.status_code == 200
    header, *rows = csv.text.strip().splitlines()
    columns = header.split(",")
    r_col, d_col = columns.index("R [ohm]"), columns.index("D [N m s/rad]")
    assert len(rows) == 6 and all(row.split(",")[r_col] == "" and row.split(",")[d_col] for row in rows)
    for kind in ("svg", "png"):
        assert api.get(f"/api/v1/actuators/EMA-0001/trend.{kind}").status_code == 200, kind
    assert api.get("/api/v1/fleet.csv").status_code == 200


def test_a_friction_fault_on_current_driven_tests_is_flagged(api: Api) -> None:
    for seed in range(5):
        assert api.upload(make_current_record(seed)).status_code == 201
    worn = REFERENCE.scaled(D=1.3)  # +30 % friction: beyond the 20 % alarm threshold
    for seed in (5, 6):
        r = api.upload(make_current_record(seed, params=worn))
        assert r.status_code == 201, r.text
    assert r.json()["health"]["parameters"]["D"]["level"] == "alarm"
    a = api.get("/api/v1/actuators/EMA-0001").json()
    assert a["status"] == "alarm" and a["blame"] == ["D"] and a["fault"] == "friction"
    assert 25.0 < a["worst_change_pct"] < 35.0
    alarms = api.get("/api/v1/alarms", params={"actuator_id": "EMA-0001"}).json()["data"]
    assert [(x["cause"], x["parameters"]) for x in alarms] == [("friction", ["D"])]


def test_current_driven_tests_leave_a_voltage_baseline_whole_and_carry_its_alarm(api: Api) -> None:
    for seed in range(5):
        assert api.upload(make_record(seed)).status_code == 201
    before = api.get("/api/v1/actuators/EMA-0001").json()["baseline"]
    assert set(before["parameters"]) == {"R", "L", "D", "J", "Kt", "Ke"}
    r = api.upload(make_current_record(5))
    assert r.status_code == 201 and r.json()["status"] == "ok", r.text
    after = api.get("/api/v1/actuators/EMA-0001").json()["baseline"]
    assert after["parameters"] == before["parameters"] and after["tests"] == before["tests"]
    health = r.json()["health"]["parameters"]
    assert {k: v["role"] for k, v in health.items() if k in ("D", "J")} == {"D": "test", "J": "test"}
    assert all(health[k]["role"] == "carried" for k in ("R", "L", "Kt", "Ke"))
    # a winding fault seen by voltage tests stays on the actuator through a current-driven test
    wound = REFERENCE.scaled(R=1.15, L=1.2)
    for seed in (6, 7):
        assert api.upload(make_record(seed, params=wound)).status_code == 201
    assert api.get("/api/v1/actuators/EMA-0001").json()["status"] == "alarm"
    r = api.upload(make_current_record(8, params=wound))
    assert r.status_code == 201
    a = api.get("/api/v1/actuators/EMA-0001").json()
    assert a["status"] == "alarm" and a["fault"] == "winding" and set(a["blame"]) >= {"L"}
    trend = api.get("/api/v1/actuators/EMA-0001/trend").json()
    assert trend["parameters"]["R"]["value"][-1] is None
    assert not math.isnan(trend["parameters"]["D"]["value"][-1])

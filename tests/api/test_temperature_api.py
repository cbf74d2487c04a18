"""Temperature and like units through the API, on SQLite and PostgreSQL.

Oracles: the simulation's 20 C truth (the referred baseline recovers it, the as-measured one
would not), the contract's ranges (422 naming the field, nothing stored), and the like-unit rule
(a unit 40 % off in D among five healthy siblings is an outlier and is judged against its model
before its own baseline forms).
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import Any

import pytest

from actuator.identification.perturbation import run_test
from actuator.identification.records import record_from_trajectory
from actuator.model.params import REFERENCE, PhysicalParams
from actuator.model.thermal import Thermal, at_temperature
from tests.api.conftest import CONSTANTS, Api

TEMPS = [-5.0, 50.0, 10.0, 58.0, 0.0, 30.0, -8.0]


def _record(
    seed: int, actuator_id: str, p20: PhysicalParams = REFERENCE, temperature_c: float | None = None
) -> dict[str, Any]:
    plant = p20 if temperature_c is None else PhysicalParams(**at_temperature(p20.as_dict(), temperature_c))
    when = datetime(2026, 3, 1, tzinfo=UTC) + timedelta(days=seed)
    traj = run_test(plant, seed=seed, duration_s=1.5)
    return record_from_trajectory(
        traj, 1000.0, actuator_id=actuator_id, started_at=when, temperature_c=temperature_c
    )


def _register(api: Api, actuator_id: str, **extra: Any) -> Any:
    return api.post("/api/v1/actuators", {"actuator_id": actuator_id, "constants": CONSTANTS, **extra})


def _problem(r: Any, status: int, *words: str) -> str:
    assert r.status_code == status, r.text
    detail: str = r.json()["detail"]
    for w in words:
        assert w in detail, detail
    return detail


def test_a_bad_temperature_is_422_naming_the_field_and_stores_nothing(api: Api) -> None:
    assert _register(api, "EMA-0001").status_code == 201
    good = _record(1, "EMA-0001")
    for value in (200.5, -61, "20", True):
        _problem(api.upload({**good, "temperature_c": value}), 422, "temperature_c")
    assert api.get("/api/v1/actuators/EMA-0001/tests").json()["count"] == 0


def test_thermal_is_set_by_a_maintainer_within_its_physical_range(api: Api) -> None:
    _problem(_register(api, "EMA-0001", thermal={"alpha_R": 0.01}), 422, "alpha_R", "[0.002, 0.006]")
    r = _register(api, "EMA-0001", model="L5", thermal={"beta_K": -0.001})
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["model"] == "L5"
    assert body["thermal"]["alpha_R"] == pytest.approx(0.00393) and body["thermal"]["beta_K"] == -0.001
    assert body["thermal"]["source"] == "actuator"
    patch = api.client.patch
    path = "/api/v1/actuators/EMA-0001"
    assert patch(path, json={"thermal": {"alpha_R": 0.004}}, headers=api.h("viewer")).status_code == 403
    _problem(
        patch(path, json={"thermal": {"beta_K": 0.0005}}, headers=api.h("maintainer")),
        422,
        "beta_K",
        "[-0.004, 0.0]",
    )
    _problem(patch(path, json={"thermal": {"alpha_R": "x"}}, headers=api.h("maintainer")), 422, "alpha_R")
    r = patch(path, json={"thermal": {"alpha_R": 0.0040, "beta_K": -0.0011}}, headers=api.h("maintainer"))
    assert r.status_code == 200 and r.json()["thermal"]["alpha_R"] == 0.004
    r = patch(path, json={"thermal": None}, headers=api.h("maintainer"))
    assert r.json()["thermal"]["source"] == "material"


def test_health_and_trend_use_the_referred_parameters(api: Api) -> None:
    assert _register(api, "EMA-0001").status_code == 201
    truth = REFERENCE.as_dict()
    for k, t in enumerate(TEMPS[:5]):
        r = api.upload(_record(k, "EMA-0001", temperature_c=t))
        assert r.status_code == 201, r.text
        analysis = r.json()["analysis"]
        assert r.json()["temperature_c"] == t
        ref = analysis["referred"]
        assert abs(ref["parameters"]["R"] - truth["R"]) < 4 * ref["std"]["R"]
    a = api.get("/api/v1/actuators/EMA-0001").json()
    # The baseline is at 20 C: within 1 % of the truth, though the tests ranged from -5 to 58 C.
    assert a["baseline"]["parameters"]["R"] == pytest.approx(truth["R"], rel=0.01)
    assert a["baseline"]["parameters"]["Kt"] == pytest.approx(truth["Kt"], rel=0.005)
    assert a["status"] == "ok"
    est = a["thermal"]["estimated"]["alpha_R"]
    assert est is not None and abs(est["value"] - 0.00393) < 4 * est["std"] + 1e-4
    assert not est["far_from_material"]
    # The fleet list leaves the fit out (one query less per actuator): read the actuator for it.
    assert api.get("/api/v1/actuators").json()["data"][0]["thermal"]["estimated"] is None
    tr = api.get("/api/v1/actuators/EMA-0001/trend").json()
    assert tr["temperature_c"] == TEMPS[:5] and all(tr["referred"])
    hot = TEMPS.index(58.0)
    r_col = tr["parameters"]["R"]
    # As measured at 58 C, R is ~15 % up; referred, within the noise of the baseline.
    assert r_col["measured_change_pct"][hot] == pytest.approx(100 * 0.00393 * 38, abs=2.0)
    assert abs(r_col["change_pct"][hot]) < 1.5
    csv_rows = api.get("/api/v1/actuators/EMA-0001/trend.csv").text.splitlines()
    assert csv_rows[1 + hot].split(",")[5] == "58.0"  # the temperature column
    # A winding fault, R +8 % at 20 C, tested hot and cold: found and blamed on R.
    for k, t in enumerate(TEMPS[5:], start=5):
        api.upload(_record(k, "EMA-0001", REFERENCE.scaled(R=1.08), temperature_c=t))
    a = api.get("/api/v1/actuators/EMA-0001").json()
    assert a["status"] in ("watch", "alarm") and a["blame"][0] == "R" and "D" not in a["blame"]


def test_new_coefficients_re_refer_the_history(api: Api) -> None:
    assert _register(api, "EMA-0001").status_code == 201
    rec = _record(1, "EMA-0001", temperature_c=60.0)
    assert api.upload(rec).status_code == 201
    uid = rec["test_uid"]
    before = api.get(f"/api/v1/tests/{uid}").json()["analysis"]["referred"]["parameters"]["R"]
    r = api.client.patch(
        "/api/v1/actuators/EMA-0001", json={"thermal": {"alpha_R": 0.005}}, headers=api.h("maintainer")
    )
    assert r.status_code == 200
    after = api.get(f"/api/v1/tests/{uid}").json()["analysis"]["referred"]["parameters"]["R"]
    assert after == pytest.approx(before * (1 + 0.00393 * 40) / (1 + 0.005 * 40), rel=1e-9)
    assert Thermal(0.005).factors(60.0)["R"] == pytest.approx(1.2)


def test_a_record_without_temperature_has_no_referred(api: Api) -> None:
    assert _register(api, "EMA-0001").status_code == 201
    r = api.upload(_record(1, "EMA-0001"))
    assert r.status_code == 201
    assert r.json()["analysis"]["referred"] is None and r.json()["temperature_c"] is None


def test_a_worn_unit_is_an_outlier_of_its_model_and_judged_by_its_fleet_baseline(api: Api) -> None:
    for n in range(5):
        aid = f"EMA-01{n:02d}"
        assert _register(api, aid, model="L5").status_code == 201
        p20 = REFERENCE.scaled(R=1 + 0.02 * (n - 2), D=1 + 0.015 * (n - 2), J=1 - 0.01 * (n - 2))
        assert api.upload(_record(10 + n, aid, p20, temperature_c=TEMPS[n])).status_code == 201
    assert _register(api, "EMA-0199", model="L5").status_code == 201
    r = api.upload(_record(30, "EMA-0199", REFERENCE.scaled(D=1.4), temperature_c=55.0))
    assert r.status_code == 201
    a = api.get("/api/v1/actuators/EMA-0199").json()
    assert a["outlier"]["outlier"] and a["outlier"]["parameters"] == ["D"], a["outlier"]
    assert a["outlier"]["z"]["D"] > 5
    # Its own baseline needs five tests; against its model it is at watch or alarm from the first.
    assert a["baseline"]["state"] == "forming"
    assert a["status"] in ("watch", "alarm") and a["blame"] == ["D"]
    m = api.get("/api/v1/fleet/models/L5").json()
    assert m["n_units"] == 6 and m["parameters"]["D"]["n"] == 6
    flagged = [u["actuator_id"] for u in m["units"] if u["outlier"]]
    assert flagged == ["EMA-0199"]
    models = api.get("/api/v1/fleet/models").json()
    assert models["data"] == [{"model": "L5", "n_units": 6, "outliers": 1}]
    _problem(api.get("/api/v1/fleet/models/nope"), 404, "nope")

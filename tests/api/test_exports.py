"""CSV exports of a trend and of the fleet table: every number as the JSON API has it."""

from __future__ import annotations

import csv
import io
import math

from actuator.model.params import PARAMETER_NAMES, REFERENCE
from tests.api.conftest import CONSTANTS, Api, ApiWith, make_record


def _rows(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


def _same(cell: str, value: float | None) -> bool:
    if value is None:
        return cell == ""
    return math.isclose(float(cell), value, rel_tol=1e-12, abs_tol=1e-12)


def test_trend_csv_matches_the_trend(api: Api) -> None:
    for k in range(8):
        params = REFERENCE.scaled(D=1.0 + 0.02 * max(0, k - 5))
        assert api.upload(make_record(k, params=params)).status_code == 201
    r = api.get("/api/v1/actuators/EMA-0001/trend.csv")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/csv")
    assert 'filename="EMA-0001-trend.csv"' in r.headers["content-disposition"]
    rows = _rows(r.text)
    header = r.text.splitlines()[0].split(",")
    assert header[:6] == ["time [UTC]", "test_uid", "accepted", "status", "baseline_id", "temperature [degC]"]
    assert "R [ohm]" in header and "D std [N m s/rad]" in header and "Kt change [%]" in header
    trend = api.get("/api/v1/actuators/EMA-0001/trend").json()
    assert [x["test_uid"] for x in rows] == trend["test_uid"]
    for i, row in enumerate(rows):
        assert row["time [UTC]"] == trend["t"][i]
        assert row["accepted"] == ("true" if trend["accepted"][i] else "false")
        assert row["temperature [degC]"] == ""  # none recorded yet
        for p in PARAMETER_NAMES:
            col = trend["parameters"][p]
            unit = header[header.index(f"{p} change [%]") - 2].split("[", 1)[1]
            assert _same(row[f"{p} [{unit}"], col["value"][i])
            assert _same(row[f"{p} std [{unit}"], col["std"][i])
            assert _same(row[f"{p} change [%]"], col["change_pct"][i])
            assert _same(row[f"{p} change std [%]"], col["std_pct"][i])
    assert api.get("/api/v1/actuators/NOPE/trend.csv").status_code == 404


def test_fleet_csv_matches_the_fleet(api_with: ApiWith) -> None:
    with api_with(clock_rate=1440.0) as api:
        for aid in ("EMA-0001", "EMA-0002", "EMA-0003"):
            body = {"actuator_id": aid, "name": f"unit {aid[-1]}", "constants": CONSTANTS}
            assert api.post("/api/v1/actuators", body, role="admin").status_code == 201
        for k in range(7):
            assert api.upload(make_record(k, "EMA-0002")).status_code == 201
        r = api.get("/api/v1/fleet.csv", params={"sort": "actuator_id"})
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
        header = r.text.splitlines()[0]
        assert "time_to_alarm [s, demo clock: 1 day per minute]" in header
        rows = _rows(r.text)
        fleet = api.get("/api/v1/actuators", params={"sort": "actuator_id"}).json()["data"]
        assert [x["actuator_id"] for x in rows] == [a["actuator_id"] for a in fleet]
        for row, a in zip(rows, fleet, strict=True):
            assert row["status"] == a["status"] and row["name"] == a["name"]
            assert int(row["tests"]) == a["tests_count"]
            assert row["forecast"] == ((a["forecast"] or {}).get("state") or "")
        assert rows[1]["forecast_reason"]  # EMA-0002 has tests: it says why there is no estimate
        only = _rows(api.get("/api/v1/fleet.csv", params={"q": "0003"}).text)
        assert [x["actuator_id"] for x in only] == ["EMA-0003"]
        assert api.get("/api/v1/fleet.csv", params={"sort": "nope"}).status_code == 422

"""The loop trend: baseline, levels and alarms on the four load parameters, JSON, CSV and PNG,
on SQLite and PostgreSQL. Oracles: the simulated plants' truth (a friction 50 % above the
baseline's), the alarm lifecycle, and that the condition-monitoring alarms are left alone."""

from __future__ import annotations

import csv
import io
import json
from functools import cache
from typing import Any

import pytest

from actuator.control.loop_experiment import LoopExperiment, run_loop_experiment
from actuator.identification.records import loop_record
from actuator.model.params import REFERENCE
from tests.api.conftest import CONSTANTS, Api

SHORT = LoopExperiment(duration_s=4.0)  # small records: the statistics are tested in actuator/


@cache
def _record(seed: int, friction: float) -> str:
    plant = REFERENCE.scaled(D=friction)
    rec = run_loop_experiment(plant, experiment=SHORT, seed=seed, current_loop_hz=None)
    data = loop_record(rec.demand, rec.x, rec.rate_hz, rec.force_per_unit, x_ref=rec.x_ref)
    data["started_at"] = f"2026-01-{seed:02d}T00:00:00Z"
    return json.dumps(data)


def _upload(api: Api, seed: int, friction: float = 1.0) -> Any:
    r = api.client.post(
        "/api/v1/loop-tests",
        content=_record(seed, friction),
        headers={**api.h("gateway"), "Content-Type": "application/json"},
    )
    assert r.status_code == 201, r.text
    assert r.json()["accepted"], r.json()["reasons"]
    return r.json()


def _register(api: Api) -> None:
    body = {"actuator_id": "EMA-0001", "constants": CONSTANTS}
    assert api.post("/api/v1/actuators", body).status_code == 201


def _loop_alarms(api: Api) -> list[dict[str, Any]]:
    data = api.get("/api/v1/alarms", params={"actuator_id": "EMA-0001"}).json()["data"]
    return [a for a in data if a["cause"].startswith("loop_")]


def test_a_friction_rise_is_trended_and_alarmed(api: Api) -> None:
    assert (
        api.post("/api/v1/actuators", {"actuator_id": "EMA-0001", "constants": CONSTANTS}).status_code == 201
    )
    for seed in range(1, 6):
        _upload(api, seed)
    trend = api.get("/api/v1/actuators/EMA-0001/loop-trend").json()
    assert trend["count"] == 5 and trend["baseline"]["n"] == 5 and trend["level"] == "ok"
    assert all(p["in_baseline"] for p in trend["points"])
    assert trend["monitored"] == ["mass_kg", "viscous_Ns_per_m", "coulomb_N"]  # offset: trended only
    assert _loop_alarms(api) == []
    worn = _upload(api, 6, friction=1.5)
    trend = api.get("/api/v1/actuators/EMA-0001/loop-trend").json()
    last = trend["points"][-1]
    assert last["test_uid"] == worn["test_uid"] and not last["in_baseline"]
    assert last["change_pct"]["viscous_Ns_per_m"] == pytest.approx(50.0, abs=2.0)
    assert abs(last["change_pct"]["mass_kg"]) < 2.0
    assert last["levels"] == {"mass_kg": "ok", "viscous_Ns_per_m": "alarm", "coulomb_N": "ok"}
    assert trend["level"] == "alarm"
    alarms = _loop_alarms(api)
    assert [(a["cause"], a["severity"], a["parameters"]) for a in alarms] == [
        ("loop_friction", "alarm", ["viscous_Ns_per_m"])
    ]
    assert api.get("/api/v1/actuators/EMA-0001").json()["open_alarms"] == 1
    # the condition monitoring's assessment (no perturbation test here) leaves the loop alarm alone
    assert api.get("/api/v1/actuators/EMA-0001").json()["status"] == "unknown"
    # back to normal: with hysteresis (3 tests inside 80 % of the watch threshold) the alarm holds
    # for two tests and clears at the third, then waits for its acknowledgement
    for seed in (7, 8):
        _upload(api, seed)
        (alarm,) = _loop_alarms(api)
        assert (alarm["state"], alarm["severity"]) == ("active_unacknowledged", "alarm"), seed
    _upload(api, 9)
    (alarm,) = _loop_alarms(api)
    assert alarm["state"] == "cleared_unacknowledged"


def test_a_loop_alarm_softens_and_clears_with_hysteresis(api: Api) -> None:
    """Alarm (friction +50 %) -> watch only after three tests under 80 % of the alarm threshold
    (+12 %: watch, inside 16 %) -> cleared only after three under 80 % of the watch threshold."""
    _register(api)
    for seed in range(1, 6):
        _upload(api, seed)
    _upload(api, 6, friction=1.5)
    seen = []
    for seed, friction in ((7, 1.12), (8, 1.12), (9, 1.12), (10, 1.0), (11, 1.0), (12, 1.0)):
        point = _upload(api, seed, friction)
        trend = api.get("/api/v1/actuators/EMA-0001/loop-trend").json()["points"][-1]
        assert trend["test_uid"] == point["test_uid"]
        (alarm,) = _loop_alarms(api)
        seen.append((trend["levels"]["viscous_Ns_per_m"], alarm["severity"], alarm["state"]))
    active = "active_unacknowledged"
    assert seen == [
        ("watch", "alarm", active),  # the condition is milder at once; the alarm holds
        ("watch", "alarm", active),
        ("watch", "watch", active),  # three tests inside 16 %: softens
        ("ok", "watch", active),  # back to normal; held
        ("ok", "watch", active),
        ("ok", "watch", "cleared_unacknowledged"),  # three tests inside 8 %: clears
    ]
    kinds = [e["kind"] for e in api.get(f"/api/v1/alarms/{alarm['alarm_id']}/history").json()]
    assert kinds.count("raised") == 1 and kinds[-1] == "returned_to_normal"


def test_the_loop_trend_as_csv_and_png(api: Api) -> None:
    assert (
        api.post("/api/v1/actuators", {"actuator_id": "EMA-0001", "constants": CONSTANTS}).status_code == 201
    )
    empty = api.get("/api/v1/actuators/EMA-0001/loop-trend").json()
    assert empty["count"] == 0 and empty["baseline"] is None and empty["level"] == "unknown"
    for seed in (1, 2):
        _upload(api, seed)
    r = api.get("/api/v1/actuators/EMA-0001/loop-trend.csv")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    rows = list(csv.reader(io.StringIO(r.text)))
    assert len(rows) == 3 and rows[0][:4] == ["time [UTC]", "test_uid", "fit [%]", "level"]
    assert "mass_kg [kg]" in rows[0] and "offset_N std [N]" in rows[0]
    mass = float(rows[1][rows[0].index("mass_kg [kg]")])
    assert mass == pytest.approx(15791.4, rel=0.01)
    png = api.get("/api/v1/actuators/EMA-0001/loop-trend.png")
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert api.get("/api/v1/actuators/EMA-0099/loop-trend").status_code == 404

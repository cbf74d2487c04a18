"""The fleet list by model, and what a unit's health is judged against while its baseline forms.

Oracles: the registry itself (which actuator was given which model), and the changes computed
here from the API's own numbers: against the actuator's active baseline, or, while its own forms,
against its model's fleet baseline (the median of its siblings' referred values, each unit's one
test being its value), with the truth of the simulation as a sanity bound (D +20 %).
"""

from __future__ import annotations

import csv
import io
import statistics
from typing import Any

import pytest

from actuator.model.params import REFERENCE
from tests.api.conftest import Api
from tests.api.test_temperature_api import TEMPS, _problem, _record, _register

SIBLINGS = [f"EMA-01{n:02d}" for n in range(5)]


def _fleet(api: Api, **query: Any) -> list[str]:
    body = api.get("/api/v1/actuators", params={"limit": 500, "sort": "actuator_id", **query}).json()
    ids = [a["actuator_id"] for a in body["data"]]
    assert body["count"] == len(ids)
    return ids


def _five_siblings_and_a_new_unit(api: Api, d_factor: float = 1.2) -> None:
    for n, aid in enumerate(SIBLINGS):
        assert _register(api, aid, model="L5").status_code == 201
        p20 = REFERENCE.scaled(R=1 + 0.02 * (n - 2), D=1 + 0.015 * (n - 2), J=1 - 0.01 * (n - 2))
        assert api.upload(_record(10 + n, aid, p20, temperature_c=TEMPS[n])).status_code == 201
    assert _register(api, "EMA-0199", model="L5").status_code == 201
    r = api.upload(_record(30, "EMA-0199", REFERENCE.scaled(D=d_factor), temperature_c=55.0))
    assert r.status_code == 201, r.text


def test_the_fleet_list_and_its_csv_filter_by_model(api: Api) -> None:
    given = {"EMA-0001": "L5", "EMA-0002": "L7", "EMA-0003": "L5", "EMA-0004": None, "EMA-0005": "L5 mk2"}
    for aid, model in given.items():
        extra = {"model": model} if model else {}
        assert _register(api, aid, **extra).status_code == 201
    api.upload(_record(1, "EMA-0003"))
    for model in ("L5", "L7", "L5 mk2"):
        want = sorted(a for a, m in given.items() if m == model)
        assert _fleet(api, model=model) == want, model
        rows = list(csv.reader(io.StringIO(api.get("/api/v1/fleet.csv", params={"model": model}).text)))
        assert sorted(r[0] for r in rows if r and r[0].startswith("EMA-")) == want
    assert _fleet(api, model="L9") == []  # a model nobody has: an empty page, like a search
    assert _fleet(api) == sorted(given)  # no filter: everyone, with or without a model
    # With the other filters: ANDed.
    assert _fleet(api, model="L5", q="0003") == ["EMA-0003"]
    assert _fleet(api, model="L5", status="unknown") == ["EMA-0001", "EMA-0003"]  # no baseline yet
    assert _fleet(api, model="L5", status="ok") == []
    for bad in ("", "a/b", "x" * 65):
        _problem(api.get("/api/v1/actuators", params={"model": bad}), 422, "model")


def test_a_forming_unit_of_a_model_gives_its_change_against_the_model(api: Api) -> None:
    _five_siblings_and_a_new_unit(api, d_factor=1.2)
    a = api.get("/api/v1/actuators/EMA-0199").json()
    assert a["baseline"]["state"] == "forming" and a["baseline_source"] == "model"
    latest_d = a["latest"]["referred"]["parameters"]["D"]
    siblings = [api.get(f"/api/v1/actuators/{s}").json() for s in SIBLINGS]
    median_d = statistics.median(s["latest"]["referred"]["parameters"]["D"] for s in siblings)
    want = 100.0 * (latest_d - median_d) / median_d
    assert 15.0 < want < 25.0  # the simulation's D is 20 % above the siblings' spread of +-3 %
    assert a["change_pct"]["D"] == pytest.approx(want, rel=1e-9, abs=1e-9)
    assert a["worst_parameter"] == "D" and a["worst_change_pct"] == pytest.approx(abs(want), abs=1e-4)
    # The forecast is the model's, not "no baseline yet".
    assert a["forecast"]["state"] != "no_baseline"
    assert a["forecast"]["change_pct"] == pytest.approx(want, abs=1e-6)
    # The fleet list says the same.
    listed = api.get("/api/v1/actuators", params={"model": "L5"}).json()["data"]
    row = next(x for x in listed if x["actuator_id"] == "EMA-0199")
    assert row["baseline_source"] == "model" and row["change_pct"] == a["change_pct"]
    # The trend: the test's change against the model's baseline, and which baseline it is.
    tr = api.get("/api/v1/actuators/EMA-0199/trend").json()
    assert tr["baseline_source"] == ["model"]
    assert tr["model_baseline"]["D"] == pytest.approx(median_d, rel=1e-12)
    assert tr["parameters"]["D"]["change_pct"][0] == pytest.approx(want, abs=1e-5)


def test_an_own_baseline_and_none_say_so(api: Api) -> None:
    _five_siblings_and_a_new_unit(api)
    # A sibling with its own baseline: five more tests form it (the first one counts too).
    aid = SIBLINGS[0]
    for k in range(5):
        assert api.upload(_record(40 + k, aid, temperature_c=TEMPS[k])).status_code == 201
    a = api.get(f"/api/v1/actuators/{aid}").json()
    assert a["baseline"]["state"] == "active" and a["baseline_source"] == "own"
    base, last = a["baseline"]["parameters"], a["latest"]["referred"]["parameters"]
    for p in ("R", "D", "Kt"):
        assert a["change_pct"][p] == pytest.approx(100 * (last[p] - base[p]) / base[p], rel=1e-6, abs=1e-6)
    assert set(api.get(f"/api/v1/actuators/{aid}/trend").json()["baseline_source"]) == {"own"}
    # A unit of no model, baseline forming: judged against nothing.
    assert _register(api, "EMA-0900").status_code == 201
    assert api.upload(_record(60, "EMA-0900")).status_code == 201
    lone = api.get("/api/v1/actuators/EMA-0900").json()
    assert lone["status"] == "unknown" and lone["baseline_source"] is None and lone["change_pct"] is None
    tr = api.get("/api/v1/actuators/EMA-0900/trend").json()
    assert tr["baseline_source"] == [None] and tr["model_baseline"] is None
    assert tr["parameters"]["D"]["change_pct"] == [None]

"""The forecast in the API: a time to alarm with its interval, or the reason there is none; the
clock the times are on; the first baseline's ``since``."""

from __future__ import annotations

from datetime import UTC, datetime

from actuator.model.params import REFERENCE
from tests.api.conftest import Api, ApiWith, make_record


def test_forecast_states_through_the_api(api: Api) -> None:
    # Four tests: the baseline (five) is still forming.
    for k in range(4):
        assert api.upload(make_record(k)).status_code == 201
    a = api.get("/api/v1/actuators/EMA-0001").json()
    assert a["time_to_alarm"] is None
    assert a["forecast"]["state"] == "no_baseline"
    assert "forms from the first 5 accepted tests" in a["forecast"]["reason"]
    # The first baseline covers every test: its `since` is the first test's time, not 1970.
    assert datetime.fromisoformat(a["baseline"]["since"]) == datetime(2026, 1, 1, tzinfo=UTC)

    # Friction rising 1 %/day from test 5: after ten such tests, D has an estimate whose
    # interval holds the truth (the baseline is healthy, so +20 % at test 5 + 20 = day 25).
    for k in range(4, 16):
        params = REFERENCE.scaled(D=1.0 + 0.01 * max(0, k - 5))
        assert api.upload(make_record(k, params=params)).status_code == 201
    a = api.get("/api/v1/actuators/EMA-0001").json()
    f = a["forecast"]
    assert f["state"] == "estimate" and f["parameter"] == "D"
    assert a["time_to_alarm"] is not None and a["time_to_alarm"]["seconds"] == f["seconds"]
    last_day, truth_s = 15, (25 - 15) * 86400.0
    assert f["low_s"] <= truth_s <= f["high_s"], (f, last_day)
    assert abs(f["slope_pct_per_day"] - 1.0) < 0.2
    assert set(a["forecasts"]) == {"R", "L", "D", "J", "Kt", "Ke"}
    assert a["forecasts"]["R"]["state"] in ("not_significant", "estimate")
    assert a["forecasts"]["R"]["reason"].startswith(("trend not significant after", "projected"))
    assert datetime.fromisoformat(a["baseline"]["since"]).year == 2026

    trend = api.get("/api/v1/actuators/EMA-0001/trend").json()
    assert trend["forecast"] == f and trend["forecasts"] == a["forecasts"]
    assert trend["clock"] == {"rate": 1.0, "label": "plant clock", "demo": False}
    assert all(b["since"].startswith("2026-") for b in trend["baselines"])
    assert api.get("/api/v1/actuators/EMA-0001/baselines").json()["data"][0]["since"].startswith("2026-01-01")


def test_the_demo_clock_is_said(api_with: ApiWith) -> None:
    with api_with(clock_rate=1440.0) as api:
        clock = api.get("/api/v1/fleet/clock").json()
        assert clock == {"rate": 1440.0, "label": "demo clock: 1 day per minute", "demo": True}
        assert api.get("/api/v1/fleet/summary").json()["clock"] == clock
    with api_with(clock_rate=60.0) as api:
        assert api.get("/api/v1/fleet/clock").json()["label"] == "demo clock: 1 hour per minute"

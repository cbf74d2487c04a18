"""Hand-made bad input: every case a 4xx that names the field, never a 500, on SQLite and PostgreSQL.

Each test is a finding of an outside review (schemathesis and by hand) that used to answer 500, or
to accept what it should refuse; the comment says what it did before.
"""

from __future__ import annotations

import json
from typing import Any

import pytest

from tests.api.conftest import CONSTANTS, Api, make_record

NEW = {"actuator_id": "EMA-9", "constants": CONSTANTS}


def _problem(r: Any, status: int, *words: str) -> str:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    detail: str = r.json()["detail"]
    for word in words:
        assert word in detail, detail
    return detail


def _register(api: Api, actuator_id: str = "EMA-0001", **extra: Any) -> Any:
    return api.post("/api/v1/actuators", {"actuator_id": actuator_id, "constants": CONSTANTS, **extra})


# --- times ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("started_at", "why"),
    [
        ("2026-01-01T00:00:00", "timezone"),  # was a 500 on PostgreSQL (naive time)
        ("0001-01-01T00:00:00+01:00", "year"),  # was a 500: overflow on conversion to UTC
        ("9999-12-31T23:59:59-01:00", "year"),  # the same at the other end
        ("0001-01-01T00:00:00Z", "year"),
        ("1969-12-31T23:59:59Z", "year"),
        ("2100-01-01T00:00:00Z", "year"),
    ],
)
def test_started_at_without_timezone_or_out_of_range_is_422(api: Api, started_at: str, why: str) -> None:
    _problem(api.upload(make_record(1, started_at=started_at)), 422, "started_at", why)


def test_started_at_in_any_timezone_is_stored_in_utc(api: Api) -> None:
    r = api.upload(make_record(1, started_at="2026-03-01T09:30:00+05:30"))
    assert r.status_code == 201, r.text
    assert r.json()["started_at"] in ("2026-03-01T04:00:00Z", "2026-03-01T04:00:00+00:00")


def test_rebaseline_since_without_timezone_is_422(api: Api) -> None:
    _register(api)
    r = api.post("/api/v1/actuators/EMA-0001/baselines", {"reason": "x", "since": "2026-01-01T00:00:00"})
    _problem(r, 422, "since")


# --- integers beyond the columns ------------------------------------------------------------------


@pytest.mark.parametrize(
    "path",
    [
        "/api/v1/actuators?offset=9223372036854775808",  # was a 500: beyond int64
        "/api/v1/alarms?offset=2147483648",  # beyond int32, the column type on PostgreSQL
        "/api/v1/alarms/9223372036854775808",
        "/api/v1/alarms/2147483648/history",
        "/api/v1/audit?offset=99999999999999999999",
    ],
)
def test_integers_beyond_the_columns_are_422(api: Api, path: str) -> None:
    field = "offset" if "offset" in path else "alarm_id"
    _problem(api.get(path, role="admin"), 422, field)


def test_request_ids_beyond_int32_are_422(api: Api) -> None:
    _problem(api.post("/api/v1/test-requests/2147483648/claim", role="gateway"), 422, "request_id")
    r = api.post("/api/v1/test-requests/2147483648/complete", {"ok": False}, role="gateway")
    _problem(r, 422, "request_id")


def test_the_largest_int32_id_is_just_not_found(api: Api) -> None:
    _problem(api.get("/api/v1/alarms/2147483647"), 404)


# --- null, NUL, NaN -------------------------------------------------------------------------------


def test_patch_with_null_name_or_tags_is_422_and_null_thresholds_drops_them(api: Api) -> None:
    _register(api, thresholds={"watch_pct": {"D": 12.0}})
    for field in ("name", "tags"):  # {"name": null} was a 500 (NOT NULL column)
        r = api.client.patch("/api/v1/actuators/EMA-0001", json={field: None}, headers=api.h("maintainer"))
        _problem(r, 422, field, "may not be null")
    r = api.client.patch("/api/v1/actuators/EMA-0001", json={"thresholds": None}, headers=api.h("maintainer"))
    assert r.status_code == 200 and r.json()["thresholds"] is None
    assert api.get("/api/v1/actuators/EMA-0001/thresholds").json()["watch_pct"]["D"] == 10.0


@pytest.mark.parametrize(
    ("method", "path", "body", "field"),
    [  # PostgreSQL refuses NUL in text: each was a 500 there
        ("get", "/api/v1/actuators?q=a%00b", None, "q"),
        ("get", "/api/v1/actuators/EMA%000001", None, "actuator_id"),
        ("get", "/api/v1/alarms?actuator_id=EMA%00", None, "actuator_id"),
        ("get", "/api/v1/tests/a%00b", None, "test_uid"),
        (
            "post",
            "/api/v1/actuators",
            {"actuator_id": "EMA-9", "constants": CONSTANTS, "name": "a\0b"},
            "name",
        ),
        (
            "post",
            "/api/v1/actuators",
            {"actuator_id": "EMA-9", "constants": CONSTANTS, "tags": {"k": "\0"}},
            "tags",
        ),
        ("post", "/api/v1/actuators", {"actuator_id": "EMA\u00009", "constants": CONSTANTS}, "actuator_id"),
        ("post", "/api/v1/alarms/1/ack", {"comment": "brakes\0"}, "comment"),
        ("post", "/api/v1/actuators/EMA-0001/baselines", {"reason": "\0"}, "reason"),
    ],
)
def test_nul_characters_are_422_naming_the_field(
    api: Api, method: str, path: str, body: Any, field: str
) -> None:
    _register(api)
    if method == "get":
        r = api.get(path, role="maintainer")
    else:
        r = api.post(path, body, role="maintainer")
    _problem(r, 422, field)


@pytest.mark.parametrize(
    ("payload", "field"),
    [  # SQLite stored these and answered null, which breaks the response schema
        ('"known": {"Ke": Infinity}', "known.Ke"),
        ('"known": {"Ke": NaN}', "known.Ke"),
        ('"known": {"J": 1e999}', "known.J"),
        ('"known": {"Ke": -1}', "known.Ke"),
        ('"known": {"Ke": true}', "known.Ke"),
        ('"known": {"Q": 1.0}', "known"),
        ('"known": {"Kt": 0.05, "J": 1e-5}', "Kt or J"),
    ],
)
def test_non_finite_or_unknown_known_constants_are_422(api: Api, payload: str, field: str) -> None:
    body = '{"actuator_id": "EMA-0001", "constants": ' + json.dumps(CONSTANTS) + ", " + payload + "}"
    headers = {**api.h("maintainer"), "Content-Type": "application/json"}
    _problem(api.client.post("/api/v1/actuators", content=body, headers=headers), 422, field)
    assert api.get("/api/v1/actuators").json()["count"] == 0


@pytest.mark.parametrize("value", ["Infinity", "-Infinity", "NaN", "1e999", "true", '"1.0"'])
def test_non_finite_or_non_numeric_constants_are_422(api: Api, value: str) -> None:
    constants = json.dumps(CONSTANTS).replace("10.0", value)
    body = '{"actuator_id": "EMA-0001", "constants": ' + constants + "}"
    headers = {**api.h("maintainer"), "Content-Type": "application/json"}
    _problem(api.client.post("/api/v1/actuators", content=body, headers=headers), 422, "gear_ratio")


def test_nan_in_an_upload_says_to_use_null(api: Api) -> None:
    body = json.dumps(make_record(1)).replace('"u": [', '"u": [NaN, ', 1)
    headers = {**api.h("gateway"), "Content-Type": "application/json"}
    r = api.client.post("/api/v1/tests", content=body, headers=headers)
    _problem(r, 422, "NaN/Infinity are not JSON", "use null")


# --- test requests --------------------------------------------------------------------------------


def _running_request(api: Api) -> int:
    _register(api)
    rid = int(api.post("/api/v1/actuators/EMA-0001/test-requests").json()["request_id"])
    assert api.post(f"/api/v1/test-requests/{rid}/claim", role="gateway").status_code == 200
    return rid


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"ok": True, "test_uid": "x" * 10_000}, "test_uid"),  # was a 500: longer than the column
        ({"ok": True, "test_uid": "not-a-uuid"}, "test_uid"),
        ({"ok": True}, "test_uid"),
        ({"ok": "yes"}, "ok"),
        ({"ok": False, "detail": "no\0pe"}, "detail"),
    ],
)
def test_complete_with_a_bad_test_uid_is_422(api: Api, body: dict[str, Any], field: str) -> None:
    rid = _running_request(api)
    _problem(api.post(f"/api/v1/test-requests/{rid}/complete", body, role="gateway"), 422, field)
    assert api.get("/api/v1/test-requests", role="gateway").json()["data"][0]["state"] == "running"


# --- upload registration --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "actuator_id", ["../../etc/passwd", "<script>alert(1)</script>", "EMA\u00000001", "E" * 10_000, "", "a b"]
)
def test_upload_registration_follows_the_actuator_id_rule(api: Api, actuator_id: str) -> None:
    # These were registered on upload (POST /actuators refused them); ids with / were unreachable.
    _problem(api.upload(make_record(1, actuator_id=actuator_id)), 422, "actuator_id")
    _problem(_register(api, actuator_id), 422, "actuator_id")
    assert api.get("/api/v1/actuators").json()["count"] == 0


def test_the_longest_valid_id_registers_on_upload(api: Api) -> None:
    long_id = "A" * 64
    assert api.upload(make_record(1, actuator_id=long_id)).status_code == 201
    assert api.get(f"/api/v1/actuators/{long_id}").status_code == 200


# --- media types and strict types -----------------------------------------------------------------


@pytest.mark.parametrize(
    "ctype", ["text/plain", "application/x-www-form-urlencoded", "application/xml", None]
)
def test_upload_that_is_not_json_is_415(api: Api, ctype: str | None) -> None:
    headers = api.h("gateway") | ({"Content-Type": ctype} if ctype else {})
    r = api.client.post("/api/v1/tests", content=json.dumps(make_record(1)), headers=headers)
    _problem(r, 415, "application/json")
    assert api.get("/api/v1/actuators").json()["count"] == 0


def test_upload_as_json_with_a_charset_is_accepted(api: Api) -> None:
    headers = api.h("gateway") | {"Content-Type": "application/json; charset=utf-8"}
    r = api.client.post("/api/v1/tests", content=json.dumps(make_record(1)), headers=headers)
    assert r.status_code == 201, r.text


def test_other_bodies_that_are_not_json_are_415(api: Api) -> None:
    _register(api)
    headers = api.h("maintainer") | {"Content-Type": "text/plain"}
    r = api.client.patch("/api/v1/actuators/EMA-0001", content='{"name": "x"}', headers=headers)
    _problem(r, 415)
    r = api.client.put("/api/v1/fleet/thresholds", content="{}", headers=api.h("admin") | headers)
    _problem(r, 415)


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        (("sample_rate_hz",), True, "sample_rate_hz"),  # was read as 1 Hz
        (("sample_rate_hz",), "1000", "sample_rate_hz"),
        (("constants", "gear_ratio"), True, "gear_ratio"),
        (("constants", "amplifier_gain"), False, "amplifier_gain"),
        (("limits",), {"supply_v": True}, "supply_v"),
        (("known",), {"Ke": True}, "known"),
        (("signals", "u", 3), True, "signals.u.3"),
        (("signals", "w", 0), "1.5", "signals.w.0"),
    ],
)
def test_record_numbers_are_strict(api: Api, path: tuple[Any, ...], value: Any, field: str) -> None:
    rec = make_record(1)
    target: Any = rec
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    _problem(api.upload(rec), 422, field)


def test_integers_still_count_as_numbers_in_a_record(api: Api) -> None:
    rec = make_record(1)
    rec["sample_rate_hz"] = 1000
    rec["constants"]["gear_ratio"] = 10
    rec["signals"]["u"] = [round(v) for v in rec["signals"]["u"]]
    rec["signals"]["i"][5] = None
    r = api.upload(rec)
    assert r.status_code == 201, r.text
    assert r.json()["sample_rate_hz"] == 1000.0


# --- thresholds -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("override", "field", "bound"),
    [
        ({"cusum_h": 1e308}, "cusum_h", "50"),  # silently turned alarms off
        ({"cusum_h": 0}, "cusum_h", "0"),
        ({"cusum_k": 1e9}, "cusum_k", "10"),
        ({"n_baseline": 10**9}, "n_baseline", "100"),
        ({"trend_window": 10**6}, "trend_window", "1000"),
        ({"trend_confidence": 0.999999999}, "trend_confidence", "0.9999"),
        ({"watch_pct": {"D": 1e308}}, "watch_pct.D", "1000"),
        ({"alarm_pct": {"R": -5}}, "alarm_pct.R", "0"),
        ({"cusum_h": True}, "cusum_h", "number"),
    ],
)
def test_thresholds_out_of_their_ranges_are_422_naming_field_and_bound(
    api: Api, override: dict[str, Any], field: str, bound: str
) -> None:
    _register(api)
    r = api.client.put("/api/v1/fleet/thresholds", json=override, headers=api.h("admin"))
    _problem(r, 422, field, bound)
    patch = {"thresholds": override}
    r = api.client.patch("/api/v1/actuators/EMA-0001", json=patch, headers=api.h("maintainer"))
    _problem(r, 422, field, bound)
    assert api.get("/api/v1/actuators/EMA-0001/thresholds").json()["cusum_h"] == 5.0


def test_thresholds_in_range_are_taken(api: Api) -> None:
    r = api.client.put(
        "/api/v1/fleet/thresholds", json={"cusum_h": 50, "n_baseline": 100}, headers=api.h("admin")
    )
    assert r.status_code == 200, r.text
    assert r.json()["cusum_h"] == 50 and r.json()["n_baseline"] == 100


# --- raw signals ----------------------------------------------------------------------------------


def test_raw_signals_with_missing_or_huge_samples_and_tiny_rates_answer_null(api: Api) -> None:
    holed = make_record(1)
    holed["signals"]["u"][7] = None  # was a 500: NaN is not JSON
    huge = make_record(2)
    huge["signals"]["i"][3] = 1e39  # beyond float32: stored as inf, was a 500
    tiny = make_record(3)
    tiny["sample_rate_hz"] = 1e-320  # times beyond float range, was a 500
    for rec in (holed, huge, tiny):
        assert api.upload(rec).status_code == 201
    raw = api.get(f"/api/v1/tests/{holed['test_uid']}/raw").json()
    assert raw["u"][7] is None and raw["u"][6] == pytest.approx(holed["signals"]["u"][6], rel=1e-6)
    raw = api.get(f"/api/v1/tests/{huge['test_uid']}/raw").json()
    assert raw["i"][3] is None and len(raw["i"]) == len(huge["signals"]["i"])
    raw = api.get(f"/api/v1/tests/{tiny['test_uid']}/raw").json()
    assert raw["t"][0] == 0.0 and raw["t"][1] is None

"""Records whose analysis overflows: a clear answer, never a 500, and nothing half stored.

Oracle: the contract allows any finite sample, so a record scaled by 1e300 (its squares overflow
to infinity) is valid input. Its analysis must come back as a refused test (201, ``accepted``
false, with reasons) or a 422 that says why, on SQLite and on PostgreSQL (whose JSON has no NaN);
the stored row must read back as it was answered.
"""

from __future__ import annotations

from tests.api.conftest import Api, make_current_record, make_record
from tests.api.test_loop_tests import _body, _register, _upload

HUGE = 1e300


def test_a_closed_loop_record_whose_fit_overflows_is_stored_as_refused(api: Api) -> None:
    _register(api)
    body, _ = _body(1)
    body["signals"]["x"] = [v * HUGE for v in body["signals"]["x"]]
    r = _upload(api, body)
    assert r.status_code == 201, r.text
    assert r.json()["accepted"] is False and r.json()["reasons"]
    again = _upload(api, body)  # the stored row answers the retry
    assert again.status_code == 200 and again.json() == r.json()
    assert api.get(f"/api/v1/loop-tests/{body['test_uid']}").json() == r.json()


def test_a_current_driven_record_whose_fit_overflows_is_stored_as_refused(api: Api) -> None:
    rec = make_current_record(0)
    rec["signals"]["x"] = [v * HUGE for v in rec["signals"]["x"]]
    r = api.upload(rec)
    assert r.status_code == 201, r.text
    analysis = r.json()["analysis"]
    assert analysis["accepted"] is False and analysis["reasons"]
    assert api.get(f"/api/v1/tests/{rec['test_uid']}").json()["analysis"] == analysis


def test_a_voltage_record_whose_analysis_overflows_is_a_422(api: Api) -> None:
    rec = make_record(0)
    rec["signals"]["u"] = [v * HUGE for v in rec["signals"]["u"]]
    r = api.upload(rec)
    assert r.status_code == 422, r.text
    assert "cannot be analysed" in r.json()["detail"]
    assert api.get(f"/api/v1/tests/{rec['test_uid']}").status_code == 404  # nothing stored

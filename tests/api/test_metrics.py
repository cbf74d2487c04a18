"""GET /metrics: Prometheus text that counts what happened (SQLite and PostgreSQL)."""

from __future__ import annotations

from prometheus_client.parser import text_string_to_metric_families

from actuator.model.params import REFERENCE
from backend.metrics import refusal_reason
from tests.api.conftest import Api, ApiWith, make_record


def scrape(api: Api) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    r = api.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    return {
        (s.name, tuple(sorted(s.labels.items()))): s.value
        for family in text_string_to_metric_families(r.text)
        for s in family.samples
    }


def test_metrics_count_uploads_refusals_alarms_and_the_outbox(api_with: ApiWith) -> None:
    with api_with(webhook_allow_private=True, webhook_worker=False) as api:
        assert api.get("/metrics", role=None).status_code == 401, "a read like any other"
        hook = {"url": "http://127.0.0.1:9/x", "events": ["alarm.raised", "test.refused"]}
        assert api.post("/api/v1/webhooks", hook, role="admin").status_code == 201
        for seed in range(5):
            api.upload(make_record(seed))
        api.upload(make_record(6, params=REFERENCE.scaled(D=1.3)))  # an alarm
        dead = make_record(7)
        dead["signals"]["w"] = [0.0] * len(dead["signals"]["w"])
        assert api.upload(dead).json()["analysis"]["accepted"] is False
        assert api.upload(make_record(1)).status_code == 200
        assert (
            api.client.post(
                "/api/v1/tests",
                content=b"{",
                headers={**api.h("gateway"), "Content-Type": "application/json"},
            ).status_code
            == 422
        )
        m = scrape(api)
        assert m[("ema_uploads_total", (("outcome", "accepted"),))] == 6
        assert m[("ema_uploads_total", (("outcome", "refused"),))] == 1
        assert m[("ema_uploads_total", (("outcome", "repeated"),))] == 1
        assert m[("ema_uploads_total", (("outcome", "invalid"),))] == 1
        assert m[("ema_refusals_total", (("reason", "dead_sensor"),))] == 1
        assert m[("ema_analysis_seconds_count", ())] == 9
        assert m[("ema_analysis_seconds_sum", ())] > 0
        assert m[("ema_open_alarms", (("severity", "alarm"),))] == 1
        assert m[("ema_open_alarms", (("severity", "watch"),))] == 0
        assert m[("ema_webhook_outbox_depth", ())] == 2, "raised + refused, not sent: no worker"
        assert m[("ema_webhook_deliveries_total", (("state", "delivered"),))] == 0
        assert m[("ema_webhook_failed_attempts_total", ())] == 0


def test_refusal_reason_labels() -> None:
    assert refusal_reason("speed never changes: the sensor or its channel is dead") == "dead_sensor"
    assert refusal_reason("the model fit R_T^2 is 80.0 %, below the 95 % threshold") == "poor_fit"
    assert refusal_reason("too little excitation: the estimate is too uncertain (J)") == "low_excitation"
    assert refusal_reason("something new") == "other"

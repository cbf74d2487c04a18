"""``GET /metrics`` in the Prometheus text format (prometheus-client).

Counted in this process: uploads by outcome, refusals by reason, the analysis time. Read from the
database at each scrape, so that every server process reports the same figures: open alarms by
severity, webhook deliveries by state, failed webhook tries, and the outbox depth (deliveries
still pending).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, Counter, Histogram, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from db.models import Alarm, WebhookAttempt, WebhookDelivery

__all__ = ["CONTENT_TYPE_LATEST", "Metrics", "refusal_reason"]

# A refusal's reason is a sentence with numbers in it; the label is its kind, from a fixed list.
_REASONS: tuple[tuple[str, str], ...] = (
    ("sample rate", "sample_rate"),
    ("unequal lengths", "unequal_lengths"),
    ("non-finite", "non_finite"),
    ("the record lasts", "too_short"),
    ("never changes", "dead_sensor"),
    ("is clipped", "clipped"),
    ("exceeds the", "voltage_saturated"),
    ("limit: the drive saturated", "current_saturated"),
    ("non-physical", "non_physical"),
    ("fit r_t^2", "poor_fit"),
    ("excitation", "low_excitation"),
    ("revers", "reversing"),
)


def refusal_reason(reason: str) -> str:
    """The label of a refusal's reason (``other`` for one not on the list)."""
    low = reason.lower()
    for needle, label in _REASONS:
        if needle in low:
            return label
    return "other" if re.search(r"\w", low) else "unknown"


class _FromDatabase(Collector):
    def __init__(self, sessions: sessionmaker[Session]) -> None:
        self.sessions = sessions

    def collect(self) -> Iterator[Any]:
        alarms = GaugeMetricFamily("ema_open_alarms", "Open alarms by severity", labels=["severity"])
        deliveries = CounterMetricFamily(
            "ema_webhook_deliveries", "Webhook deliveries by state", labels=["state"]
        )
        failures = CounterMetricFamily("ema_webhook_failed_attempts", "Webhook tries that failed")
        depth = GaugeMetricFamily("ema_webhook_outbox_depth", "Webhook deliveries still to send")
        with self.sessions() as session:
            by_severity = dict(
                session.execute(
                    select(Alarm.severity, func.count())
                    .where(Alarm.is_open.is_(True))
                    .group_by(Alarm.severity)
                ).all()
            )
            by_state = dict(
                session.execute(
                    select(WebhookDelivery.state, func.count()).group_by(WebhookDelivery.state)
                ).all()
            )
            failed = session.scalar(
                select(func.count()).select_from(WebhookAttempt).where(WebhookAttempt.error.is_not(None))
            )
        for severity in ("watch", "alarm"):
            alarms.add_metric([severity], float(by_severity.get(severity, 0)))
        for state in ("delivered", "failed"):
            deliveries.add_metric([state], float(by_state.get(state, 0)))
        failures.add_metric([], float(failed or 0))
        depth.add_metric([], float(by_state.get("pending", 0)))
        yield from (alarms, deliveries, failures, depth)


class Metrics:
    """One application's metrics (a registry of its own: tests start many applications)."""

    def __init__(self, sessions: sessionmaker[Session] | None = None) -> None:
        self.registry = CollectorRegistry()
        self.uploads = Counter(
            "ema_uploads",
            "Test uploads by outcome: accepted, refused (stored with reasons), repeated, invalid",
            ["outcome"],
            registry=self.registry,
        )
        self.refusals = Counter(
            "ema_refusals", "Reasons of refused tests, by kind", ["reason"], registry=self.registry
        )
        self.analysis_seconds = Histogram(
            "ema_analysis_seconds",
            "Time to parse, check and analyse one upload [s]",
            buckets=(0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0),
            registry=self.registry,
        )
        for outcome in ("accepted", "refused", "repeated", "invalid"):
            self.uploads.labels(outcome)
        if sessions is not None:
            self.registry.register(_FromDatabase(sessions))

    def upload(self, status: int, test: dict[str, Any] | None) -> None:
        """Count an upload from its HTTP status and the stored test (the API's shape)."""
        if test is None or status >= 400:
            self.uploads.labels("invalid").inc()
            return
        if status == 200:
            self.uploads.labels("repeated").inc()
            return
        analysis = test.get("analysis") or {}
        if analysis.get("accepted"):
            self.uploads.labels("accepted").inc()
            return
        self.uploads.labels("refused").inc()
        for reason in analysis.get("reasons") or []:
            self.refusals.labels(refusal_reason(str(reason))).inc()

    def render(self) -> bytes:
        return generate_latest(self.registry)

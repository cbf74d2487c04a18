"""Upload the spool to the backend: ordered, retried with exponential backoff and jitter.

`Backend` is a thin httpx client of the few endpoints a gateway uses, with its gateway key.
`Uploader.drain` takes the spool in order and classifies every answer:

===================================  =====================================================
answer                               what happens to the item
===================================  =====================================================
201 new, 200 repeat (same test_uid)  removed: the backend has it
409, 413, 422 (refused for good)     quarantined with the backend's reason
404 unknown actuator                 kept, and the next item is tried (another actuator)
401, 403 (the key)                   kept; the pass stops, retried after a backoff
connection error, time-out, 5xx      kept; the pass stops, retried after a backoff
429, or 503 with Retry-After         kept; the pass stops, retried after Retry-After
===================================  =====================================================

The pass stops at the first transient failure so that nothing overtakes an older item; the wait
before the next pass doubles from ``base_s`` up to ``cap_s`` and is drawn uniformly from its upper
half (jitter: gateways that lost the backend together do not come back together). When the
backend says how long to wait (``Retry-After`` in seconds or as an HTTP date, e.g. a 503 while
its database restarts), the wait is that, up to ``cap_s``, plus up to a quarter more as jitter.
"""

from __future__ import annotations

import logging
import random
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from email.utils import parsedate_to_datetime
from typing import Any

import httpx

from gateway.clock import Clock
from gateway.control.config import Estimate
from gateway.service.spool import Spool, SpoolCorruptError, SpoolItem

__all__ = [
    "Backend",
    "BackendUnavailableError",
    "Backoff",
    "DrainReport",
    "Uploader",
    "retry_after",
]

log = logging.getLogger(__name__)


class BackendUnavailableError(Exception):
    """The backend could not be reached or answered with a server error; the message says which.

    ``retry_after_s`` is the backend's Retry-After [s], when it gave one.
    """

    def __init__(self, message: str, retry_after_s: float | None = None) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


def retry_after(response: httpx.Response) -> float | None:
    """The Retry-After of an answer [s] (delay seconds or an HTTP date), None without a valid one."""
    value = response.headers.get("Retry-After", "").strip()
    if not value:
        return None
    if value.isdigit():
        return float(value)
    try:
        when = parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return max(0.0, (when - datetime.now(UTC)).total_seconds())


@dataclass(frozen=True)
class Backoff:
    """Exponential backoff with jitter.

    Parameters
    ----------
    base_s : float
        Wait after the first failure [s].
    factor : float
        Growth per further failure.
    cap_s : float
        Longest wait [s].
    """

    base_s: float = 1.0
    factor: float = 2.0
    cap_s: float = 300.0

    def delay(self, failures: int, rng: random.Random) -> float:
        """The wait after ``failures`` consecutive failures (>= 1) [s], in ``[d/2, d]``."""
        # The exponent is bounded: a backend down for a long time means thousands of failures, and
        # 2.0 ** 1024 is a float overflow (it stopped the gateway), long after the cap is reached.
        grown = self.base_s * self.factor ** min(max(0, failures - 1), 64)
        d = min(self.cap_s, grown)
        return d * (0.5 + 0.5 * rng.random())


def problem_detail(response: httpx.Response) -> str:
    """The backend's one-line reason for an error answer."""
    try:
        body = response.json()
    except ValueError:
        body = None
    if isinstance(body, dict) and isinstance(body.get("detail"), str):
        return str(body["detail"])
    return f"HTTP {response.status_code} {response.reason_phrase}".strip()


class Backend:
    """The backend's API as the gateway uses it.

    Parameters
    ----------
    url : str
        Base URL, e.g. ``http://127.0.0.1:8000``.
    api_key : str or None
        A gateway key (``ema keys create --role gateway``); without one nothing can be uploaded.
    timeout_s : float
        Per request [s]: an upload is analysed before the backend answers.
    transport : httpx.BaseTransport, optional
        For tests (e.g. ``httpx.MockTransport``).
    """

    def __init__(
        self,
        url: str,
        api_key: str | None,
        *,
        timeout_s: float = 60.0,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        self.url = url.rstrip("/")
        self.has_key = bool(api_key)
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self.client = httpx.Client(
            base_url=f"{self.url}/api/v1", headers=headers, timeout=timeout_s, transport=transport
        )

    def close(self) -> None:
        """Close the connection pool."""
        self.client.close()

    @contextmanager
    def _calling(self) -> Iterator[None]:
        try:
            yield
        except httpx.TransportError as exc:
            raise BackendUnavailableError(
                f"backend unreachable at {self.url} ({type(exc).__name__})"
            ) from None

    def _request(self, method: str, path: str, **kw: Any) -> httpx.Response:
        with self._calling():
            r = self.client.request(method, path, **kw)
        if r.status_code >= 500 or r.status_code == 429:
            raise BackendUnavailableError(
                f"backend at {self.url} answered {r.status_code}: {problem_detail(r)}", retry_after(r)
            )
        return r

    def upload(self, record_json: bytes) -> httpx.Response:
        """``POST /tests`` with a record's JSON."""
        return self._request(
            "POST", "/tests", content=record_json, headers={"Content-Type": "application/json"}
        )

    def upload_loop(self, record_json: bytes) -> httpx.Response:
        """``POST /loop-tests`` with a closed-loop record's JSON (``ema.loop/1``)."""
        return self._request(
            "POST", "/loop-tests", content=record_json, headers={"Content-Type": "application/json"}
        )

    def complete(self, request_id: int, body: dict[str, Any]) -> httpx.Response:
        """``POST /test-requests/{id}/complete``."""
        return self._request("POST", f"/test-requests/{request_id}/complete", json=body)

    def claim(self, request_id: int, kinds: tuple[str, ...] = ("test",)) -> httpx.Response:
        """``POST /test-requests/{id}/claim?kind=...``: 200 ours, 409 someone else's (or a kind not
        in ``kinds``, the kinds of test this gateway says it runs)."""
        return self._request(
            "POST", f"/test-requests/{request_id}/claim", params=[("kind", k) for k in kinds]
        )

    def report_live_loops(self, actuator_ids: list[str], ttl_s: float) -> httpx.Response:
        """``PUT /live-loops``: the actuators this gateway runs closed loop, for ``ttl_s`` [s]."""
        return self._request("PUT", "/live-loops", json={"actuator_ids": actuator_ids, "ttl_s": ttl_s})

    def pending_requests(self) -> list[dict[str, Any]]:
        """Pending test requests, oldest first (``GET /test-requests?state=pending``)."""
        r = self._request("GET", "/test-requests", params={"state": "pending", "limit": 500})
        if r.status_code != 200:
            raise BackendUnavailableError(f"cannot list test requests: {problem_detail(r)}")
        data = r.json().get("data", [])
        return [d for d in data if isinstance(d, dict)]

    def get_actuator(self, actuator_id: str) -> httpx.Response:
        """``GET /actuators/{id}``."""
        return self._request("GET", f"/actuators/{actuator_id}")

    def register_actuator(self, body: dict[str, Any]) -> httpx.Response:
        """``POST /actuators``: 201 registered, 409 exists, 403 this key may not."""
        return self._request("POST", "/actuators", json=body)

    def latest_estimate(self, actuator_id: str) -> Estimate | None:
        """The newest accepted analysis of an actuator (None: none yet, or not registered).

        Raises
        ------
        BackendUnavailableError
            If the backend cannot be reached or refuses the request.
        """
        r = self._request("GET", f"/actuators/{actuator_id}/tests", params={"accepted": "true", "limit": 1})
        if r.status_code == 404:
            return None
        if r.status_code != 200:
            raise BackendUnavailableError(f"cannot read the tests of {actuator_id}: {problem_detail(r)}")
        for row in r.json().get("data", []):
            a = row.get("analysis") or {}
            params, std = a.get("parameters"), a.get("std")
            if a.get("accepted") and isinstance(params, dict) and isinstance(std, dict):
                return Estimate(str(row.get("test_uid")), params, std)
        return None

    def latest_loop_estimate(self, actuator_id: str) -> Estimate | None:
        """The newest accepted closed-loop identification of an actuator (None: none yet).

        Raises
        ------
        BackendUnavailableError
            If the backend cannot be reached or refuses the request.
        """
        r = self._request("GET", f"/actuators/{actuator_id}/loop-tests", params={"limit": 50})
        if r.status_code == 404:
            return None
        if r.status_code != 200:
            raise BackendUnavailableError(f"cannot read the loop tests of {actuator_id}: {problem_detail(r)}")
        for row in r.json().get("data", []):
            load, std = row.get("parameters"), row.get("std")
            if row.get("accepted") and isinstance(load, dict) and isinstance(std, dict):
                return Estimate(str(row.get("test_uid")), {}, {}, load, std, float(row["force_per_unit"]))
        return None


@dataclass
class DrainReport:
    """What one pass over the spool did."""

    uploaded: list[str] = field(default_factory=list)  # test_uids the backend now has
    repeats: list[str] = field(default_factory=list)  # of those, ones it had already
    completed: list[int] = field(default_factory=list)  # test requests answered
    quarantined: list[str] = field(default_factory=list)  # file names
    waiting: int = 0  # items left in the spool
    error: str | None = None  # why the pass stopped early
    retry_after_s: float | None = None  # the backend's Retry-After with that error [s]


class Uploader:
    """Drains the spool to the backend in order.

    Parameters
    ----------
    spool : Spool
        The spool.
    backend : Backend
        Where to.
    clock : Clock
        For the backoff (monotonic).
    rng : random.Random, optional
        Jitter (seed it in tests).
    backoff : Backoff
        Waits between failed passes.
    """

    def __init__(
        self,
        spool: Spool,
        backend: Backend,
        clock: Clock,
        rng: random.Random | None = None,
        backoff: Backoff | None = None,
    ) -> None:
        self.spool = spool
        self.backend = backend
        self.clock = clock
        self.rng = rng or random.Random()
        self.backoff = backoff or Backoff()
        self.failures = 0
        self.next_try = 0.0
        self.last_error: str | None = None

    @property
    def due(self) -> bool:
        """Whether a pass may run now (the backoff has elapsed)."""
        return self.clock.monotonic() >= self.next_try

    def drain(self, force: bool = False) -> DrainReport:
        """One pass over the spool, unless the backoff still runs (``force`` ignores it)."""
        report = DrainReport()
        if not (force or self.due):
            report.waiting = len(self.spool)
            report.error = self.last_error
            return report
        for item in self.spool.pending():
            try:
                self._one(item, report)
            except BackendUnavailableError as exc:
                report.error = str(exc)
                report.retry_after_s = exc.retry_after_s
                break
        report.waiting = len(self.spool)
        self._after(report)
        return report

    def defer(self, reason: str) -> float:
        """Count a failed pass that ended in an unexpected error; returns the wait [s]."""
        self.failures += 1
        wait = self.backoff.delay(self.failures, self.rng)
        self.next_try = self.clock.monotonic() + wait
        self.last_error = reason
        return wait

    def _after(self, report: DrainReport) -> None:
        if report.error is None:
            if self.failures:
                log.info("backend reachable again at %s", self.backend.url)
            self.failures = 0
            self.last_error = None
            return
        self.failures += 1
        if report.retry_after_s is not None:  # the backend said when: no sooner, a little later
            wait = min(self.backoff.cap_s, report.retry_after_s) * (1.0 + 0.25 * self.rng.random())
        else:
            wait = self.backoff.delay(self.failures, self.rng)
        self.next_try = self.clock.monotonic() + wait
        if report.error != self.last_error or self.failures == 1:
            log.warning(
                "%s: %d item(s) wait in the spool %s; next try in %.1f s",
                report.error,
                report.waiting,
                self.spool.dir,
                wait,
            )
        self.last_error = report.error

    def _one(self, item: SpoolItem, report: DrainReport) -> None:
        try:
            body = self.spool.load(item)
        except SpoolCorruptError as exc:
            self.spool.quarantine(item, str(exc))
            report.quarantined.append(item.path.name)
            return
        if not self.backend.has_key:
            raise BackendUnavailableError("no API key (give --api-key or set EMA_API_KEY to a gateway key)")
        if item.kind in ("test", "loop"):
            self._upload(item, body, report)
        else:
            self._complete(item, body, report)

    def _upload(self, item: SpoolItem, record: dict[str, Any], report: DrainReport) -> None:
        data = item.path.read_bytes()
        r = self.backend.upload_loop(data) if item.kind == "loop" else self.backend.upload(data)
        if r.status_code in (200, 201):
            self.spool.remove(item)
            report.uploaded.append(item.key)
            if r.status_code == 200:
                report.repeats.append(item.key)
            log.info("uploaded test %s of %s: %s", item.key, record.get("actuator_id"), _verdict(r))
        elif r.status_code in (401, 403):
            raise BackendUnavailableError(f"the backend refuses the API key: {problem_detail(r)}")
        elif r.status_code == 404:
            log.warning("test %s waits: %s", item.key, problem_detail(r))
        else:
            reason = f"the backend refused test {item.key} ({r.status_code}): {problem_detail(r)}"
            self.spool.quarantine(item, reason)
            report.quarantined.append(item.path.name)
            self._fail_completions(item.key, reason)

    def _complete(self, item: SpoolItem, body: dict[str, Any], report: DrainReport) -> None:
        rid = int(body["request_id"])
        answer = {k: body[k] for k in ("ok", "test_uid", "detail") if body.get(k) is not None}
        r = self.backend.complete(rid, answer)
        if r.status_code in (200, 404, 409):
            # 409: completed already (a crash after the answer, before the removal); 404: deleted
            self.spool.remove(item)
            report.completed.append(rid)
            if r.status_code == 200:
                state = "done" if body["ok"] else "failed"
                log.info("answered test request %d: %s", rid, state)
            else:
                log.info("test request %d needs no answer any more: %s", rid, problem_detail(r))
        elif r.status_code in (401, 403):
            raise BackendUnavailableError(f"the backend refuses the API key: {problem_detail(r)}")
        else:
            self.spool.quarantine(
                item, f"the backend refused the answer ({r.status_code}): {problem_detail(r)}"
            )
            report.quarantined.append(item.path.name)

    def _fail_completions(self, test_uid: str, reason: str) -> None:
        """A refused test cannot answer a request: turn its pending answers into failures."""
        for other in self.spool.pending():
            if other.kind != "complete":
                continue
            try:
                body = self.spool.load(other)
            except SpoolCorruptError:
                continue
            if body.get("test_uid") == test_uid:
                self.spool.rewrite(other, {**body, "ok": False, "test_uid": None, "detail": reason[:2000]})


def _verdict(r: httpx.Response) -> str:
    """``accepted`` / ``refused: reasons``, and ``a repeat`` for a 200."""
    try:
        body = r.json()
        # a test's answer nests the analysis; a closed-loop test's answer is the identification
        analysis = body.get("analysis", body) if isinstance(body, dict) else {}
    except ValueError:
        analysis = {}
    verdict = "accepted" if analysis.get("accepted") else "refused by the analysis"
    reasons = analysis.get("reasons") or []
    if reasons and not analysis.get("accepted"):
        verdict += f" ({'; '.join(str(x) for x in reasons[:2])})"
    return verdict + (" (the backend had it already)" if r.status_code == 200 else "")

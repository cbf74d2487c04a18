"""Security headers on every answer; failed authentications are limited per client address."""

from __future__ import annotations

from backend.security import CSP, AuthFailureLimiter
from tests.api.conftest import Api, ApiWith


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def test_every_answer_has_the_security_headers(api: Api) -> None:
    paths = [("/api/v1/actuators", "viewer"), ("/api/v1/actuators", None), ("/healthz", None),
             ("/api/v1/nothing-here", "viewer"), ("/docs", None), ("/openapi.json", None)]  # fmt: skip
    for path, role in paths:
        r = api.get(path, role=role)
        assert r.headers["x-content-type-options"] == "nosniff", path
        assert r.headers["x-frame-options"] == "DENY", path
        assert r.headers["referrer-policy"] == "no-referrer", path
        csp = r.headers["content-security-policy"]
        assert "frame-ancestors 'none'" in csp and "object-src 'none'" in csp, path
        if path.startswith("/api/"):
            assert r.headers["cache-control"] == "no-store", path
    assert api.get("/healthz", role=None).headers["content-security-policy"] == CSP
    assert "'unsafe-inline'" not in CSP.split("script-src")[1].split(";")[0], "no inline script"
    docs = api.get("/docs", role=None)
    # the API pages' viewers are the product's own copies: neither page nor policy names a CDN
    assert "/docs-assets/" in docs.text or "swagger-ui-bundle.js" in docs.text
    assert "http" not in docs.headers["content-security-policy"], "no outside origin allowed"


def test_failed_authentications_get_429_with_retry_after(api_with: ApiWith) -> None:
    with api_with(auth_fail_limit=5) as api:
        clock = FakeClock()
        api.client.app.state.auth_failures.clock = clock  # type: ignore[attr-defined]
        bad = {"Authorization": "Bearer ema_vi_not-a-key"}
        codes = []
        for _ in range(5):
            codes.append(api.client.get("/api/v1/actuators", headers=bad).status_code)
            clock.t += 1.0
        assert codes == [401] * 5
        r = api.client.get("/api/v1/actuators", headers=bad)
        assert r.status_code == 429 and r.headers["content-type"].startswith("application/problem+json")
        assert r.headers["retry-after"] == "55", "the oldest failure (5 s ago) leaves the 60 s window in 55 s"
        good = api.get("/api/v1/actuators", role="viewer")
        assert good.status_code == 429, "from this address, no key is tried until the wait is over"
        assert api.client.get("/api/v1/actuators").status_code == 401, "no key: not an attempt"
        clock.t += 55.0
        assert api.get("/api/v1/actuators", role="viewer").status_code == 200
        assert api.client.get("/api/v1/actuators", headers=bad).status_code == 401
        assert api.client.get("/api/v1/actuators", headers=bad).status_code == 429, "4 + 1 in the window"


def test_the_limiter_forgets_old_failures_and_bounds_its_table() -> None:
    clock = FakeClock()
    lim = AuthFailureLimiter(limit=2, window_s=60.0, clock=clock, max_clients=100)
    for n in range(1000):
        lim.failed(f"10.0.{n // 256}.{n % 256}")
    assert len(lim) == 100
    lim.failed("a")
    lim.failed("a")
    assert lim.retry_after("a") == 60 and lim.retry_after("b") is None
    clock.t += 60.0
    assert lim.retry_after("a") is None
    assert len(lim) == 99, "a's failures left the window"

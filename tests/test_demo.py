"""`ema demo` as a newcomer runs it: it starts, the dashboard answers, live tests arrive from the
gateway, and Ctrl-C (SIGINT) stops everything within 10 s."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import httpx

EMA = str(Path(sys.executable).with_name("ema"))


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_demo_starts_serves_receives_live_tests_and_stops_on_sigint(tmp_path: Path) -> None:
    port = _port()
    started = datetime.now(UTC)
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    args = [EMA, "demo", "--data-dir", str(tmp_path / "demo"), "--port", str(port), "--days", "6",
            "--test-every", "4"]  # fmt: skip
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    base = f"http://127.0.0.1:{port}"
    try:
        live = None
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and live is None:
            assert proc.poll() is None, proc.stdout.read() if proc.stdout else ""
            try:
                tests = httpx.get(
                    f"{base}/api/v1/actuators/EMA-0001/tests", params={"limit": 1}, timeout=2
                ).json()
            except (httpx.TransportError, ValueError):
                time.sleep(0.5)
                continue
            newest = tests.get("data", [])
            if newest and datetime.fromisoformat(newest[0]["received_at"]) > started and tests["count"] > 6:
                live = newest[0]
            time.sleep(0.5)
        assert live is not None, "no live test arrived from the gateway"
        assert live["analysis"]["accepted"] is True
        fleet = httpx.get(f"{base}/api/v1/actuators", timeout=5).json()
        assert fleet["count"] == 12
        page = httpx.get(f"{base}/", timeout=5)
        assert page.status_code == 200 and "<html" in page.text.lower(), "the dashboard is served at /"
    finally:
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise AssertionError("ema demo did not stop within 10 s of SIGINT") from None
    assert code == 0 and time.monotonic() - t0 < 10
    with socket.socket() as s:  # the backend is gone too: its port is free again
        s.bind(("127.0.0.1", port))

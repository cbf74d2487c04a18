"""`ema demo` as a newcomer runs it: it starts and prints the dashboard's URL before the history is
seeded, the whole history is stored, the maintainer key command it prints makes a key for its
database, live tests arrive from the gateway, the closed loops engage and their Rerun viewer
answers at the URL the banner prints, and Ctrl-C (SIGINT) or a kill (SIGTERM) stops everything,
the Rerun server too, within 10 s."""

from __future__ import annotations

import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import threading
import time
from datetime import UTC, datetime
from pathlib import Path
from urllib.parse import quote, unquote, urlsplit

import httpx
import pytest

EMA = str(Path(sys.executable).with_name("ema"))


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _accepts(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1):
            return True
    except OSError:
        return False


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_demo_starts_serves_receives_live_tests_and_stops_on_a_signal(
    tmp_path: Path, stop: signal.Signals
) -> None:
    port = _port()
    started = datetime.now(UTC)
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    args = [EMA, "demo", "--data-dir", str(tmp_path / "demo"), "--port", str(port), "--days", "6",
            "--test-every", "4"]  # fmt: skip
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out: list[str] = []
    reader = threading.Thread(target=lambda: out.extend(proc.stdout or ()), daemon=True)
    reader.start()
    base = f"http://127.0.0.1:{port}"
    gateway_log = tmp_path / "demo" / "gateway.log"
    viewer = None
    try:
        live = None
        engaged = False
        deadline = time.monotonic() + 300  # the backend alone took 60 s to start on a loaded machine
        while time.monotonic() < deadline and not (live and viewer and engaged):
            assert proc.poll() is None, "".join(out)
            if viewer is None and (
                m := re.search(r"Rerun viewer: (http://127\.0\.0\.1:\d+/\S*)", "".join(out))
            ):
                viewer = m.group(1)
            engaged = engaged or (gateway_log.exists() and "loop engaged" in gateway_log.read_text())
            if live is None:
                try:
                    tests = httpx.get(
                        f"{base}/api/v1/actuators/EMA-0001/tests", params={"limit": 1}, timeout=2
                    ).json()
                except (httpx.TransportError, ValueError):
                    tests = {}
                newest = tests.get("data", [])
                if (
                    newest
                    and datetime.fromisoformat(newest[0]["received_at"]) > started
                    and tests["count"] > 6
                ):
                    live = newest[0]
            time.sleep(0.5)
        assert viewer is not None, "the banner gives no Rerun viewer URL:\n" + "".join(out)
        assert f"{base}/?rerun={quote(viewer, safe='')}" in "".join(out), "the dashboard link carries it"
        assert live is not None, "no live test arrived from the gateway"
        assert engaged, "no closed loop engaged:\n" + gateway_log.read_text()[-3000:]
        assert live["analysis"]["accepted"] is True
        fleet = httpx.get(f"{base}/api/v1/actuators", timeout=5).json()
        assert fleet["count"] == 12
        text = "".join(out)
        first = text.index(f"dashboard:    {base}/\n")
        assert first < text.index("history seeded: 72 tests"), "the URL comes before the seeding ends"
        assert sum(a["tests_count"] for a in fleet["data"]) > 72, "the history and live tests are stored"
        assert httpx.get(f"{base}/api/v1/fleet/summary", timeout=5).json()["seeding"] is None
        command = re.search(r"\n +(\S*ema keys create --role maintainer --db \S+)\n", text)
        assert command is not None, text
        made = subprocess.run(shlex.split(command.group(1)), capture_output=True, text=True, timeout=120)
        assert made.returncode == 0, made.stderr
        key = made.stdout.split()[0]
        audit = httpx.get(f"{base}/api/v1/audit", headers={"Authorization": f"Bearer {key}"}, timeout=5)
        assert audit.status_code == 200, "a maintainer key of the demo's own database"
        page = httpx.get(f"{base}/", timeout=5)
        assert page.status_code == 200 and "<html" in page.text.lower(), "the dashboard is served at /"
        web = urlsplit(viewer)
        assert httpx.get(f"http://127.0.0.1:{web.port}/", timeout=10).status_code == 200, "the web viewer"
        grpc_port = urlsplit(unquote(web.query.removeprefix("url=")).removeprefix("rerun+")).port
    finally:
        t0 = time.monotonic()
        proc.send_signal(stop)
        try:
            code = proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise AssertionError(f"ema demo did not stop within 10 s of {stop.name}") from None
    assert code == 0 and time.monotonic() - t0 < 10
    with socket.socket() as s:  # the backend is gone too: its port is free again
        # SO_REUSEADDR as uvicorn binds: the port is free once no one listens, even while the
        # server side's closed connections sit in TIME_WAIT.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))
        s.listen()
    # and so is the Rerun server the gateway started: neither of its ports answers any more
    assert web.port is not None and grpc_port is not None
    assert not _accepts(web.port) and not _accepts(grpc_port), "a Rerun server of the demo is left"


def test_the_viewer_url_is_the_one_logged_after_the_offset_and_the_dashboard_link_carries_it(
    tmp_path: Path,
) -> None:
    from ema.demo import _viewer_url, dashboard_url

    log = tmp_path / "gateway.log"
    old = "http://127.0.0.1:1111/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A2222%2Fproxy"
    new = "http://127.0.0.1:3333/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A4444%2Fproxy"
    log.write_text(f"12:00:00.000 Rerun viewer: {old}\n")  # an earlier run's (ema demo --keep)
    offset = log.stat().st_size
    with log.open("a") as f:
        f.write(f"12:00:01.000 gateway on virtual:ema\n12:00:01.001 Rerun viewer: {new}\n")
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        assert _viewer_url(log, offset, alive, timeout=5) == new
        assert _viewer_url(log, log.stat().st_size, alive, timeout=0.3) is None  # none yet: gives up
    finally:
        alive.kill()
        alive.wait()
    t0 = time.monotonic()
    assert _viewer_url(log, log.stat().st_size, alive, timeout=30) is None  # the gateway stopped
    assert time.monotonic() - t0 < 2
    link = dashboard_url("http://127.0.0.1:8000", new)
    assert link == "http://127.0.0.1:8000/?rerun=" + quote(new, safe="")
    assert unquote(urlsplit(link).query.removeprefix("rerun=")) == new  # what the dashboard reads
    assert dashboard_url("http://127.0.0.1:8000", None) == "http://127.0.0.1:8000/"

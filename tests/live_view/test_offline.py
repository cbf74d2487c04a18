"""The Rerun web viewer's page passed on offline: no Google Fonts links, a loopback-only CSP on
every answer, everything else byte for byte (against a stand-in for Rerun's web server)."""

from __future__ import annotations

import random
import re
import threading
import urllib.error
import urllib.request
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from live_view.offline import CSP, OfflineViewer, strip_remote_fonts

PAGE = """<!doctype html>
<html><head>
    <link rel="icon" href="favicon.ico" sizes="16x16 32x32 48x48" />
    <link rel="preconnect" href="https://fonts.googleapis.com" />
    <link rel="preconnect" href="https://fonts.gstatic.com" crossorigin />
    <link
      href="https://fonts.googleapis.com/css2?family=Inter:wght@100;500&display=swap"
      rel="stylesheet"
    />
    <title>Rerun Viewer</title>
</head><body><script src="re_viewer.js"></script></body></html>
"""
WASM = random.Random(7).randbytes(300_000)  # more than a few of the proxy's chunks


class _Rerun(BaseHTTPRequestHandler):
    """What Rerun's tiny-http server answers: the page, the Wasm (with its length header), 404."""

    def log_message(self, format: str, *args: object) -> None:
        pass

    def do_GET(self) -> None:
        path = self.path.split("?", 1)[0]
        if path == "/":
            body, kind = PAGE.encode(), "text/html"
        elif path == "/re_viewer_bg.wasm":
            body, kind = WASM, "application/wasm"
        else:
            self.send_error(404)
            return
        self.send_response(200)
        self.send_header("Content-Type", kind)
        self.send_header("rerun-final-length", str(len(body)))
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)


@pytest.fixture
def viewer() -> Iterator[str]:
    upstream = ThreadingHTTPServer(("127.0.0.1", 0), _Rerun)
    t = threading.Thread(target=upstream.serve_forever, daemon=True)
    t.start()
    v = OfflineViewer(int(upstream.server_address[1]))
    try:
        yield f"http://127.0.0.1:{v.port}"
    finally:
        v.close()
        upstream.shutdown()
        upstream.server_close()


def test_the_page_comes_without_google_fonts_and_with_a_loopback_only_policy(viewer: str) -> None:
    with urllib.request.urlopen(f"{viewer}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A1%2Fproxy") as r:
        page = r.read().decode()
        assert r.headers["Content-Security-Policy"] == CSP
        assert r.headers["Content-Type"] == "text/html"
    assert "fonts.googleapis.com" not in page and "fonts.gstatic.com" not in page
    assert '<link rel="icon" href="favicon.ico"' in page and "<title>Rerun Viewer</title>" in page
    assert page == strip_remote_fonts(PAGE)


def test_the_policy_names_no_host_but_the_loopback_interface() -> None:
    hosts = set(re.findall(r"(?:https?|wss?)://([^:/\s;]+)", CSP))
    assert hosts == {"127.0.0.1", "localhost"}
    directives = dict(d.split(" ", 1) for d in CSP.split("; "))
    assert directives["default-src"] == "'self'"
    assert "https:" not in CSP and "*" not in directives["connect-src"].replace(":*", "")


def test_everything_else_passes_byte_for_byte_with_the_policy(viewer: str) -> None:
    req = urllib.request.Request(f"{viewer}/re_viewer_bg.wasm")
    with urllib.request.urlopen(req) as r:
        assert r.read() == WASM
        assert r.headers["Content-Type"] == "application/wasm"
        assert r.headers["rerun-final-length"] == str(len(WASM))  # the page's progress bar reads it
        assert r.headers["Content-Security-Policy"] == CSP
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(f"{viewer}/no-such-file")
    assert e.value.code == 404 and e.value.headers["Content-Security-Policy"] == CSP


def test_a_missing_rerun_server_is_a_502_not_a_hang() -> None:
    v = OfflineViewer(1)  # nothing listens on port 1
    try:
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(f"http://127.0.0.1:{v.port}/", timeout=10)
        assert e.value.code == 502
    finally:
        v.close()

"""The Rerun web viewer served so that nothing in it tries to leave the machine.

The web viewer that the bundled ``rerun --serve-web`` hosts reaches out from the browser even with
``RERUN_ANALYTICS=0`` (that variable silences the server only): its page loads the Inter font from
``fonts.googleapis.com``, and its Wasm posts telemetry to ``tel.rerun.io``, asks
``api.github.com`` for the latest release and, on the welcome screen, fetches the examples from
``app.rerun.io``. Rerun 0.41's web viewer has no switch for its telemetry or version check; the
welcome screen has one (``hide_welcome_screen`` in the viewer's address, which `viewer_url` adds).

So an `OfflineViewer` stands in front of Rerun's web server on a loopback port and passes every
request on, with two changes: the page comes without its Google Fonts links (the viewer draws
with its own bundled fonts; only the loading text used Inter), and every answer carries a
Content-Security-Policy that lets the page talk to the loopback interface only. The browser then
refuses the telemetry, version and example requests before they are made: on an isolated plant
network nothing waits on a time-out, and on a connected one nothing is sent.
"""

from __future__ import annotations

import http.client
import logging
import re
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import ClassVar

__all__ = ["CSP", "OfflineViewer", "strip_remote_fonts"]

log = logging.getLogger("live_view")

#: What the viewer's page may load and talk to: itself and the loopback interface (the gRPC
#: stream is on another loopback port). The Wasm needs 'wasm-unsafe-eval'; the page's own inline
#: scripts and styles 'unsafe-inline'.
CSP = "; ".join(
    [
        "default-src 'self'",
        "script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval'",
        "style-src 'self' 'unsafe-inline'",
        "img-src 'self' data: blob:",
        "font-src 'self' data:",
        "connect-src 'self' http://127.0.0.1:* ws://127.0.0.1:* http://localhost:* ws://localhost:*",
        "worker-src 'self' blob:",
        "media-src 'self' blob:",
        "frame-src 'none'",
        "object-src 'none'",
        "base-uri 'self'",
        "form-action 'none'",
    ]
)

# <link ...> elements that name a Google Fonts host (preconnects and the stylesheet).
_REMOTE_FONT_LINK = re.compile(
    r"<link\b[^>]*\bhref=\"https://fonts\.(?:googleapis|gstatic)\.com[^>]*>\s*", re.IGNORECASE
)
# Headers not passed on from Rerun's server: the length changes with the page, the rest are
# about the connection itself.
_HOP = {"connection", "keep-alive", "transfer-encoding", "content-length", "server", "date"}
_CHUNK = 1 << 16


def strip_remote_fonts(html: str) -> str:
    """The viewer's page without its links to Google Fonts.

    >>> strip_remote_fonts('<link href="https://fonts.gstatic.com" rel="preconnect" />\\n<title>x</title>')
    '<title>x</title>'
    """
    return _REMOTE_FONT_LINK.sub("", html)


class _Handler(BaseHTTPRequestHandler):
    upstream_port: ClassVar[int] = 0
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: object) -> None:
        log.debug("viewer: " + format, *args)

    def do_GET(self) -> None:
        self._forward(body=True)

    def do_HEAD(self) -> None:
        self._forward(body=False)

    def _forward(self, *, body: bool) -> None:
        path = self.path.split("?", 1)[0]
        page = path in ("/", "/index.html")
        headers = {"Host": f"127.0.0.1:{self.upstream_port}"}
        # The page is rewritten, so it is asked for uncompressed; the rest passes as it comes.
        if not page and self.headers.get("Accept-Encoding"):
            headers["Accept-Encoding"] = self.headers["Accept-Encoding"]
        conn = http.client.HTTPConnection("127.0.0.1", self.upstream_port, timeout=30)
        try:
            conn.request("HEAD" if not body else "GET", self.path, headers=headers)
            r = conn.getresponse()
        except OSError as exc:
            conn.close()
            self.send_error(502, f"the Rerun web viewer server is not answering ({exc})")
            return
        try:
            self.send_response(r.status)
            for k, v in r.getheaders():
                if k.lower() not in _HOP and k.lower() != "content-security-policy":
                    self.send_header(k, v)
            self.send_header("Content-Security-Policy", CSP)
            if page and body and r.status == 200:
                data = strip_remote_fonts(r.read().decode("utf-8")).encode("utf-8")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)
                return
            if not body:
                self.send_header("Content-Length", r.getheader("Content-Length") or "0")
                self.end_headers()
                return
            # Streamed in chunks: the Wasm is tens of megabytes.
            self.send_header("Transfer-Encoding", "chunked")
            self.end_headers()
            while chunk := r.read(_CHUNK):
                self.wfile.write(b"%x\r\n%s\r\n" % (len(chunk), chunk))
            self.wfile.write(b"0\r\n\r\n")
        except OSError as exc:  # Rerun's server gone, or the browser went away mid-answer
            log.debug("viewer: %s %s: %s", self.command, self.path, exc)
            self.close_connection = True
        finally:
            conn.close()


class OfflineViewer:
    """Rerun's web viewer, passed on from ``upstream_port`` on a loopback ``port`` with its
    Google Fonts links removed and a loopback-only Content-Security-Policy.

    Parameters
    ----------
    upstream_port : int
        The port of Rerun's own web viewer server (on 127.0.0.1).
    port : int
        The loopback port to serve on (0: a free one; see `port`).

    Attributes
    ----------
    port : int
        The port it serves on.
    """

    def __init__(self, upstream_port: int, port: int = 0) -> None:
        handler = type("_ViewerHandler", (_Handler,), {"upstream_port": upstream_port})
        self._httpd = ThreadingHTTPServer(("127.0.0.1", port), handler)
        self._httpd.daemon_threads = True
        self.port = int(self._httpd.server_address[1])
        self._thread = threading.Thread(
            target=self._httpd.serve_forever, name="ema-rerun-viewer", daemon=True
        )
        self._thread.start()

    def close(self) -> None:
        """Stop serving."""
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=5)

"""HTTPS: ``ema serve --ssl-certfile/--ssl-keyfile`` (or EMA_SSL_*) serves the API over TLS."""

from __future__ import annotations

import shutil
import socket
import ssl
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
import uvicorn

from backend.app import create_app
from backend.config import Settings
from ema.cli import main


@pytest.fixture
def cert(tmp_path: Path) -> tuple[Path, Path]:
    if shutil.which("openssl") is None:
        pytest.skip("needs the openssl command to make a certificate")
    crt, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=127.0.0.1",
         "-addext", "subjectAltName=IP:127.0.0.1", "-keyout", str(key), "-out", str(crt)],
        check=True, capture_output=True, timeout=60,
    )  # fmt: skip
    return crt, key


def test_serve_passes_the_certificate_to_uvicorn(
    cert: tuple[Path, Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    seen: dict[str, Any] = {}
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: seen.update(kw))
    monkeypatch.setenv("EMA_DATA_DIR", str(tmp_path))
    crt, key = cert
    assert main(["serve", "--ssl-certfile", str(crt), "--ssl-keyfile", str(key)]) == 0
    assert seen["ssl_certfile"] == str(crt) and seen["ssl_keyfile"] == str(key)
    assert "https://127.0.0.1:8000/docs" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="go together"):
        main(["serve", "--ssl-certfile", str(crt)])
    with pytest.raises(SystemExit, match="does not exist"):
        main(["serve", "--ssl-certfile", str(tmp_path / "none.pem"), "--ssl-keyfile", str(key)])
    seen.clear()
    assert main(["serve", "--host", "0.0.0.0"]) == 0
    assert "ssl_certfile" not in seen and "clear text" in capsys.readouterr().err


def test_the_api_answers_over_https(cert: tuple[Path, Path], tmp_path: Path) -> None:
    crt, key = cert
    settings = Settings(data_dir=tmp_path, analysis_workers=0, ssl_certfile=crt, ssl_keyfile=key)
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    config = uvicorn.Config(
        create_app(settings), ssl_certfile=str(crt), ssl_keyfile=str(key), log_level="warning"
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 60
        while not server.started:
            assert thread.is_alive() and time.monotonic() < deadline, "the server did not start"
            time.sleep(0.05)
        r = httpx.get(f"https://127.0.0.1:{port}/healthz", verify=ssl.create_default_context(cafile=str(crt)))
        assert r.status_code == 200 and r.json() == {"status": "ok"}
        with pytest.raises(httpx.TransportError):
            httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=5)  # plain HTTP is not spoken
    finally:
        server.should_exit = True
        thread.join(timeout=30)
        sock.close()

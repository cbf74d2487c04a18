"""`ema keys create` and `ema serve` as a user runs them."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from backend.server_thread import wait_until_up
from ema.cli import main

EMA = str(Path(sys.executable).with_name("ema"))


def test_keys_create_prints_a_working_key_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    url = f"sqlite:///{tmp_path / 'k.db'}"
    assert main(["keys", "create", "--role", "maintainer", "--name", "cmms", "--db", url]) == 0
    out, err = capsys.readouterr()
    key = out.strip()
    assert key.startswith("ema_ma_") and len(key) > 40
    assert "shown only now" in err
    from backend.auth import lookup_key
    from db.session import make_engine, make_sessionmaker

    engine = make_engine(url)
    with make_sessionmaker(engine)() as session:
        who = lookup_key(session, key)
    engine.dispose()
    assert who is not None and who.role == "maintainer" and who.name.startswith("cmms")


def test_keys_create_rejects_an_unknown_role(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["keys", "create", "--role", "root"])
    assert exc.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_reading_commands_refuse_a_sqlite_file_that_does_not_exist(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a mistyped --db used to be created empty: "0 keys", "0 tests", and a new folder on disk
    missing = tmp_path / "typo" / "ema.db"
    url = f"sqlite:///{missing}"
    with pytest.raises(SystemExit) as exc:
        main(["keys", "list", "--db", url])
    assert f"no database at {missing}" in str(exc.value)
    with pytest.raises(SystemExit) as exc:
        main(["keys", "revoke", "1", "--db", url])
    assert f"no database at {missing}" in str(exc.value)
    assert main(["reanalyze", "--all", "--db", url]) == 1
    assert f"ema reanalyze: no database at {missing}" in capsys.readouterr().err
    assert not missing.parent.exists()
    # creating a key still creates the database (the first key comes before the first serve)
    assert main(["keys", "create", "--role", "viewer", "--db", url]) == 0
    assert main(["keys", "list", "--db", url]) == 0


def test_serve_migrates_and_answers(tmp_path: Path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    db = tmp_path / "data" / "ema.db"
    proc = subprocess.Popen(
        [EMA, "serve", "--port", str(port), "--public-read"], cwd=tmp_path, stderr=subprocess.PIPE, text=True
    )
    try:
        wait_until_up(f"http://127.0.0.1:{port}", proc, timeout_s=180)
        r = httpx.get(f"http://127.0.0.1:{port}/api/v1/actuators", timeout=5)
        assert r.status_code == 200 and r.json() == {"data": [], "count": 0}
        assert db.exists(), "the embedded SQLite file is created under ./data on first start"
        spec = httpx.get(f"http://127.0.0.1:{port}/openapi.json").json()
        assert "/api/v1/tests" in spec["paths"] and spec["info"]["title"] == "EMA fleet health"
    finally:
        proc.terminate()
        proc.wait(timeout=30)

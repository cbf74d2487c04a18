"""API keys: admins list and revoke them (API and CLI); others see a key's name, never its prefix."""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path

import pytest
from sqlalchemy import select

from backend.auth import LAST_USED_STEP, create_key, lookup_key
from db.models import ApiKey, AuditEntry, utcnow
from db.session import make_engine, make_sessionmaker
from ema.cli import main
from tests.api.conftest import Api, make_record


def test_admin_lists_keys_without_secrets(api: Api) -> None:
    r = api.get("/api/v1/keys", role="admin")
    assert r.status_code == 200
    body = r.json()
    assert body["count"] == 4
    assert {k["role"] for k in body["data"]} == {"viewer", "maintainer", "gateway", "admin"}
    for k in body["data"]:
        assert set(k) == {"key_id", "name", "role", "prefix", "created_at", "last_used_at", "revoked_at"}
        assert k["name"] == f"{k['role']} key {k['key_id']}"
    for secret in api.keys.values():
        assert secret not in r.text and secret[12:20] not in r.text
    used = {k["role"]: k["last_used_at"] for k in body["data"]}
    assert used["admin"] is not None, "this very request used the admin key"
    assert used["viewer"] is None
    for role in ("viewer", "maintainer", "gateway"):
        assert api.get("/api/v1/keys", role=role).status_code == 403


def test_a_revoked_key_is_refused_at_once(api: Api) -> None:
    assert api.get("/api/v1/actuators", role="gateway").status_code == 200
    gw = next(k for k in api.get("/api/v1/keys", role="admin").json()["data"] if k["role"] == "gateway")
    r = api.post(f"/api/v1/keys/{gw['key_id']}/revoke", role="admin")
    assert r.status_code == 200 and r.json()["revoked_at"] is not None
    assert api.get("/api/v1/actuators", role="gateway").status_code == 401
    assert api.upload(make_record(1)).status_code == 401
    again = api.post(f"/api/v1/keys/{gw['key_id']}/revoke", role="admin")
    assert again.status_code == 200 and again.json()["revoked_at"] == r.json()["revoked_at"]
    assert api.post("/api/v1/keys/9999/revoke", role="admin").status_code == 404
    assert api.post(f"/api/v1/keys/{gw['key_id']}/revoke", role="maintainer").status_code == 403
    listed = api.get("/api/v1/keys", role="admin", params={"revoked": "false"}).json()
    assert gw["key_id"] not in {k["key_id"] for k in listed["data"]}
    with api.client.app.state.sessions() as session:  # type: ignore[attr-defined]
        entries = session.scalars(select(AuditEntry).where(AuditEntry.action == "key.revoke")).all()
        assert [e.target for e in entries] == [str(gw["key_id"])], "one audit entry: the change"


def test_uploaded_by_is_the_keys_name(api: Api) -> None:
    t = api.upload(make_record(1)).json()
    gw = next(k for k in api.get("/api/v1/keys", role="admin").json()["data"] if k["role"] == "gateway")
    assert t["uploaded_by"] == gw["name"]
    assert api.keys["gateway"][:12] not in api.get(f"/api/v1/tests/{t['test_uid']}").text


def test_last_used_is_written_once_a_minute(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'k.db'}")
    from db.migrate import upgrade

    upgrade(engine)
    t0 = utcnow()
    with make_sessionmaker(engine)() as session:
        key = create_key(session, "viewer", "dash")
        session.commit()
        who = lookup_key(session, key, now=t0)
        assert who is not None and who.name == "dash" and who.key_id is not None
        row = session.get_one(ApiKey, who.key_id)
        assert row.last_used_at == t0
        lookup_key(session, key, now=t0 + LAST_USED_STEP - timedelta(seconds=1))
        assert row.last_used_at == t0
        lookup_key(session, key, now=t0 + LAST_USED_STEP)
        assert row.last_used_at == t0 + LAST_USED_STEP
    engine.dispose()


def test_cli_lists_and_revokes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    url = f"sqlite:///{tmp_path / 'k.db'}"
    assert main(["keys", "create", "--role", "gateway", "--name", "hangar-3", "--db", url]) == 0
    key = capsys.readouterr().out.strip()
    assert main(["keys", "create", "--role", "viewer", "--db", url]) == 0
    capsys.readouterr()
    assert main(["keys", "list", "--db", url]) == 0
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert lines[0].split() == ["ID", "NAME", "ROLE", "PREFIX", "CREATED", "LAST", "USED", "REVOKED"]
    assert "hangar-3" in lines[1] and "gateway" in lines[1] and "viewer key 2" in lines[2]
    assert key not in out and key[12:] not in out
    assert "2 key(s)" in err and str(tmp_path / "k.db") in err
    assert main(["keys", "revoke", "1", "--db", url]) == 0
    assert "revoked key 1 (hangar-3, gateway)" in capsys.readouterr().out
    engine = make_engine(url)
    with make_sessionmaker(engine)() as session:
        assert lookup_key(session, key) is None
    engine.dispose()
    assert main(["keys", "list", "--db", url]) == 0
    assert "hangar-3" not in capsys.readouterr().out
    assert main(["keys", "list", "--all", "--db", url]) == 0
    assert "hangar-3" in capsys.readouterr().out
    assert main(["keys", "revoke", "7", "--db", url]) == 1
    assert "no key 7" in capsys.readouterr().err


def test_cli_create_without_db_uses_the_servers_database(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("EMA_DATABASE_URL", raising=False)
    monkeypatch.setenv("EMA_DATA_DIR", str(tmp_path / "srv"))
    monkeypatch.chdir(tmp_path)
    assert main(["keys", "create", "--role", "viewer"]) == 0
    assert str(tmp_path / "srv" / "ema.db") in capsys.readouterr().err
    assert (tmp_path / "srv" / "ema.db").exists() and not (tmp_path / "data").exists()
    other = f"sqlite:///{tmp_path / 'other.db'}"
    monkeypatch.setenv("EMA_DATABASE_URL", other)
    assert main(["keys", "create", "--role", "viewer"]) == 0
    assert str(tmp_path / "other.db") in capsys.readouterr().err

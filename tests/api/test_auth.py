"""Authentication and roles: no write route answers without a key; roles are enforced."""

from __future__ import annotations

import pytest

from backend.app import create_app
from backend.config import Settings
from tests.api.conftest import CONSTANTS, Api, ApiWith, make_record

WRITE = {"POST", "PUT", "PATCH", "DELETE"}


def _concrete(path: str) -> str:
    return (
        path.replace("{actuator_id}", "EMA-0001")
        .replace("{alarm_id}", "1")
        .replace("{test_uid}", "00000000-0000-0000-0000-000000000000")
    )


def _operations(settings: Settings) -> list[tuple[str, str]]:
    """Every (method, path) of the API, from the application's own OpenAPI document."""
    paths = create_app(settings).openapi()["paths"]
    return [(m.upper(), p) for p, ops in paths.items() for m in ops if p.startswith("/api/")]


def test_every_write_route_needs_a_key(api: Api, settings: Settings) -> None:
    writes = [(m, p) for m, p in _operations(settings) if m in WRITE]
    assert len(writes) >= 6, "the route table was read"
    for method, path in writes:
        r = api.client.request(method, _concrete(path), json={})
        assert r.status_code == 401, f"{method} {path} answered {r.status_code} without a key"
        assert r.headers["content-type"].startswith("application/problem+json")


def test_every_read_route_needs_a_key_unless_public(api: Api, settings: Settings) -> None:
    reads = [p for m, p in _operations(settings) if m == "GET"]
    assert len(reads) >= 10
    for path in reads:
        assert api.client.get(_concrete(path)).status_code == 401, path


def test_public_reads_when_switched_on(settings: Settings) -> None:
    from fastapi.testclient import TestClient

    settings.public_read = True
    with TestClient(create_app(settings)) as client:
        assert client.get("/api/v1/actuators").status_code == 200
        assert client.post("/api/v1/actuators", json={}).status_code == 401, "writes still need a key"


def test_unknown_key_is_401(api: Api) -> None:
    r = api.client.get("/api/v1/actuators", headers={"Authorization": "Bearer ema_xx_nope"})
    assert r.status_code == 401 and "unknown or revoked" in r.json()["detail"]


@pytest.mark.parametrize(
    ("role", "code"), [("viewer", 403), ("gateway", 201), ("maintainer", 201), ("admin", 201)]
)
def test_who_may_register_an_actuator(api: Api, role: str, code: int) -> None:
    r = api.post("/api/v1/actuators", {"actuator_id": f"EMA-{role}", "constants": CONSTANTS}, role=role)
    assert r.status_code == code, r.text


def test_gateway_may_register_but_never_change(api: Api) -> None:
    assert (
        api.post(
            "/api/v1/actuators", {"actuator_id": "EMA-G", "constants": CONSTANTS}, role="gateway"
        ).status_code
        == 201
    )
    again = api.post("/api/v1/actuators", {"actuator_id": "EMA-G", "constants": CONSTANTS}, role="gateway")
    assert again.status_code == 409


def test_gateway_registration_can_be_switched_off(api_with: ApiWith) -> None:
    with api_with(gateway_may_register=False) as api:
        r = api.post("/api/v1/actuators", {"actuator_id": "EMA-G", "constants": CONSTANTS}, role="gateway")
        assert r.status_code == 403 and "EMA_GATEWAY_MAY_REGISTER" in r.json()["detail"]


def test_viewer_may_not_upload(api: Api) -> None:
    assert api.upload(make_record(1), role="viewer").status_code == 403


def test_gateway_may_not_change_an_existing_actuator(api: Api) -> None:
    api.post("/api/v1/actuators", {"actuator_id": "EMA-0001", "constants": CONSTANTS})
    r = api.client.patch("/api/v1/actuators/EMA-0001", json={"name": "x"}, headers=api.h("gateway"))
    assert r.status_code == 403


def test_keys_are_stored_only_as_hashes(api: Api, settings: Settings) -> None:
    from sqlalchemy import select

    from db.models import ApiKey
    from db.session import make_engine, make_sessionmaker

    engine = make_engine(settings.url)
    with make_sessionmaker(engine)() as session:
        stored = {(k.key_hash, k.prefix) for k in session.scalars(select(ApiKey))}
    engine.dispose()
    for key in api.keys.values():
        assert all(key != h and key not in h for h, _ in stored)
        assert any(key.startswith(prefix) for _, prefix in stored)


def test_openapi_refs_resolve_from_the_root(settings: Settings) -> None:
    """Strict tools (client generators) need every $ref to point into components.schemas."""
    spec = create_app(settings).openapi()
    refs: set[str] = set()

    def walk(node: object) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                refs.add(value) if key == "$ref" else walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    walk(spec)
    assert refs, "the document has references"
    schemas = spec["components"]["schemas"]
    assert all(r.startswith("#/components/schemas/") and r.rsplit("/", 1)[1] in schemas for r in refs)
    body = spec["paths"]["/api/v1/tests"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    assert body == {"$ref": "#/components/schemas/TestRecord"}
    assert "signals" in schemas["TestRecord"]["properties"]

"""Generated requests over the OpenAPI document (schemathesis, every check), on SQLite and PostgreSQL.

Schemathesis reads the application's own ``/openapi.json`` and sends each operation requests made
from its schema: valid ones, boundary values, and requests that break the schema on purpose
(wrong types, missing fields, bad Content-Type, no key). Every built-in check runs on every answer:
no 5xx, only documented statuses, answers that match their schema and Content-Type, invalid input
refused with a 4xx, valid input not refused, keys enforced. The calls carry a key of the least role
that may make them, so the authenticated paths run (and the database holds an actuator with tests,
so that reads find something). Generation is seeded and deterministic, with no example database.
"""

from __future__ import annotations

from collections.abc import Iterator
from datetime import date
from typing import Any

import pytest
import schemathesis
from fastapi.routing import APIRoute
from hypothesis import settings
from hypothesis import strategies as st
from schemathesis.python import asgi as schemathesis_asgi

from actuator.model.params import REFERENCE
from backend.api.routes import (
    actuators,
    alarms,
    fleet,
    keys,
    live_loops,
    loop_tests,
    loop_trend,
    models,
    test_requests,
    tests,
    webhooks,
)
from backend.app import create_app
from backend.auth import ROLES, Principal, hash_key, may
from backend.config import Settings
from contract.limits import YEARS
from db.models import ApiKey
from tests.api.conftest import make_record, truncate_all

MAX_EXAMPLES = 6
"""Generated cases per operation in the fuzzing phase (the coverage phase adds its own)."""

SEED = 20261216

LEAST_FIRST = ("viewer", "gateway", "maintainer", "admin")
"""Roles from the fewest permissions to the most (a gateway registers actuators on upload)."""
AUDIT_ROLE = "maintainer"  # /audit checks its role in the handler, not with a `requires` dependency


def _least_roles() -> dict[tuple[str, str], str]:
    """(METHOD, path) -> the least role whose key may call it (reads: viewer)."""
    out: dict[tuple[str, str], str] = {}
    for module in (
        actuators,
        alarms,
        fleet,
        models,
        test_requests,
        tests,
        loop_tests,
        loop_trend,
        live_loops,
        keys,
        webhooks,
    ):
        for route in module.router.routes:
            assert isinstance(route, APIRoute)
            actions = [
                d.call.__name__.removeprefix("requires_")
                for d in route.dependant.dependencies
                if getattr(d.call, "__name__", "").startswith("requires_")
            ]
            role = next(r for r in LEAST_FIRST if all(may(Principal("x", r), a) for a in actions))
            if route.path == "/audit":
                role = AUDIT_ROLE
            for method in route.methods:
                out[(method, f"/api/v1{route.path}")] = role
    return out


def _seed(client: Any, keys: dict[str, str]) -> None:
    """An actuator with a formed baseline, a refused test with a missing sample, a test request."""
    gateway = {"Authorization": f"Bearer {keys['gateway']}"}
    for seed in range(6):
        r = client.post("/api/v1/tests", json=make_record(seed, params=REFERENCE), headers=gateway)
        assert r.status_code == 201, r.text
    holed = make_record(99)
    holed["signals"]["u"][10] = None
    assert client.post("/api/v1/tests", json=holed, headers=gateway).status_code == 201
    maintainer = {"Authorization": f"Bearer {keys['maintainer']}"}
    r = client.post("/api/v1/actuators/EMA-0001/test-requests", headers=maintainer)
    assert r.status_code == 201, r.text


def _times() -> st.SearchStrategy[str]:
    """RFC 3339 date-times with the years the API takes (its pattern says 1970 to 2099).

    Schemathesis draws date-times from the whole calendar, of which the pattern lets 1 % through:
    Hypothesis would give up on the uploads ("too many examples filtered out")."""
    two = st.integers(0, 59).map("{:02d}".format)
    hour = st.integers(0, 23).map("{:02d}".format)
    fraction = st.just("") | st.integers(0, 999999).map(".{:06d}".format)
    offset = st.just("Z") | st.builds("{}{}:{}".format, st.sampled_from("+-"), hour, two)
    day = st.dates(date(YEARS[0], 1, 1), date(YEARS[1], 12, 31)).map(str)
    return st.builds("{}T{}:{}:{}{}{}".format, day, hour, two, two, fraction, offset)


schemathesis.openapi.format("date-time", _times())

CASES: dict[str, int] = {}
"""Cases run per operation on the current database, reported when its application stops."""

SPEC_APP = create_app(Settings(database_url="sqlite://", analysis_workers=0))
"""An application only for its OpenAPI document (it never starts: no database is opened)."""

STATEFUL_RULES = [
    "POST /api/v1/actuators",
    "PATCH /api/v1/actuators/{actuator_id}",
    "PUT /api/v1/fleet/thresholds",
    "POST /api/v1/webhooks",
    "PATCH /api/v1/webhooks/{webhook_id}",
    "POST /api/v1/alarms/{alarm_id}/shelve",
]
"""Operations whose bodies can be refused for a reason JSON Schema cannot state.

Thresholds are partial: what is sent is merged with the thresholds in force (the defaults, the
fleet's, the actuator's) and only then can "watch below alarm, per parameter" and "trend_min_tests
at most trend_window" be checked. A body that is valid by the schema may thus be refused with 422
naming the field; that is the right answer, so for these operations (only) the positive-data
check counts 422 among the expected statuses. Every other check runs on them as on the rest.

Webhook URLs likewise: the host is resolved and a loopback, link-local or private address is
refused (422 naming the rule), and a name that does not resolve (this machine has no DNS) too.

A shelf's end must lie in the future and within the longest shelf from now: a time that is valid
by the schema may have passed (422 naming ``until``)."""

CONFIG = schemathesis.Config.from_dict(
    {
        "seed": SEED,
        "base-url": "http://testserver",  # the host of schemathesis's ASGI client: nothing leaves the process
        "generation": {"max-examples": MAX_EXAMPLES, "deterministic": True, "database": "none"},
        "operations": [
            {
                "include-name": name,
                "checks": {
                    "positive_data_acceptance": {
                        "expected-statuses": ["2xx", "3xx", "401", "403", "404", "409", "422", "429", "5xx"]
                    }
                },
            }
            for name in STATEFUL_RULES
        ],
    }
)
schema = schemathesis.openapi.from_dict(SPEC_APP.openapi(), config=CONFIG)
ROLE_OF = _least_roles()
KEYS = {role: f"ema_{role[:2]}_schemathesis-{role}-key" for role in ROLES}
"""Role -> key; fixed, because cases (and their headers) are made when the tests are collected."""


@schema.auth(refresh_interval=None)
class RoleKeys:
    """Each call carries a key of the least role that may make it."""

    def get(self, case: Any, context: Any) -> str:
        return KEYS[ROLE_OF[(case.operation.method.upper(), case.operation.path)]]

    def set(self, case: Any, data: str, context: Any) -> None:
        case.headers = {**(case.headers or {}), "Authorization": f"Bearer {data}"}


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def target(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """The application on a fresh database, started by schemathesis's ASGI client, seeded."""
    tmp = tmp_path_factory.mktemp("schemathesis")
    if request.param == "sqlite":
        url = f"sqlite:///{tmp / 'ema.db'}"
    else:
        url = request.getfixturevalue("pg_url")
        truncate_all(url)
    # Generated keys fail authentication on purpose, hundreds of times from one address: the
    # limit on failures is raised so that those answers stay 401 and the rest are not 429.
    app = create_app(Settings(data_dir=tmp, database_url=url, analysis_workers=0, auth_fail_limit=10**6))
    try:
        with schemathesis_asgi.get_client(app) as client:  # runs the lifespan: migrations, pool
            with app.state.sessions() as session:
                for role, key in KEYS.items():
                    session.add(
                        ApiKey(name=f"{role} key", prefix=key[:12], key_hash=hash_key(key), role=role)
                    )
                session.commit()
            _seed(client, KEYS)
            yield app
    finally:
        schemathesis_asgi.shutdown_lifespans()
        reporter = request.config.pluginmanager.get_plugin("terminalreporter")
        if reporter is not None and CASES:
            per_operation = ", ".join(f"{k} {v}" for k, v in sorted(CASES.items(), key=lambda kv: -kv[1]))
            reporter.write_line(
                f"\nschemathesis on {request.param}: {sum(CASES.values())} cases over "
                f"{len(CASES)} operations ({per_operation})"
            )
        CASES.clear()


@schema.parametrize()
@settings(deadline=None)  # a valid record is analysed (tens of ms; more on a loaded machine): no deadline
def test_api_answers_every_generated_request_as_documented(case: Any, target: Any) -> None:
    CASES[case.operation.label] = CASES.get(case.operation.label, 0) + 1
    # The document was loaded without an application (at collection, before any database): the
    # calls, and the checks that send more requests, go to this one in-process.
    case.operation.app = case.operation.schema.app = target
    case.call_and_validate()

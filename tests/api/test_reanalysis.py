"""Versioned results and ``ema reanalyze``: staging, resuming, confirming, no webhooks for history.

Oracles: the analysis the upload itself made (a re-analysis of the stored float32 signals must
agree with it to a small fraction of its std), the true plant of the simulation (healthy: the
false alarm of a made-up "old method" must clear), and row counts (one result per test and
version, however often a run is interrupted and started again).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import func, select, update

from actuator.identification.version import ANALYSIS_VERSION
from backend.config import Settings
from backend.reanalysis.confirm import confirm
from backend.reanalysis.engine import Selection, analyze_batch, batches, pending_tests, run
from backend.services.health import refresh_health
from db.models import PARAMS, Actuator, Alarm, Reanalysis, TestRun, Webhook, WebhookDelivery
from db.session import make_engine, make_sessionmaker
from ema.cli import main

from .conftest import CONSTANTS, Api, make_record, truncate_all

N_TESTS = 7


def _fleet_with_old_results(api: Api, settings: Settings) -> dict[str, dict[str, float]]:
    """Seven healthy tests, then made to look analysed by an old method whose D ran 30 % high on
    the last two (a false friction alarm). Returns the upload's own parameters per test."""
    assert (
        api.post("/api/v1/actuators", {"actuator_id": "EMA-0001", "constants": CONSTANTS}).status_code == 201
    )
    for seed in range(N_TESTS):
        assert api.upload(make_record(seed)).status_code == 201
    sessions = make_sessionmaker(make_engine(settings.url))
    with sessions() as s:
        rows = list(s.scalars(select(TestRun).order_by(TestRun.started_at)))
        assert {t.analysis_version for t in rows} == {ANALYSIS_VERSION}
        assert rows[0].analysis_settings is not None and "acceptance" in rows[0].analysis_settings
        truth = {
            t.test_uid: t.parameters() | {f"s_{k}": float(getattr(t, f"s_{k}")) for k in PARAMS} for t in rows
        }
        s.execute(update(TestRun).values(analysis_version="1", analysis_settings=None))
        for t in rows[-2:]:
            t.p_D = float(t.p_D or 0.0) * 1.3
        a = s.scalars(select(Actuator)).one()
        refresh_health(s, a, settings, full=True)
        s.commit()
        assert a.status == "alarm" and a.open_alarms == 1
        # A listener on every event from now on: history must not be re-sent to it.
        s.add(
            Webhook(
                url="https://example.com/hook",
                events=["alarm.raised", "alarm.updated", "alarm.cleared", "actuator.status_changed"],
                secret="whsec_x",
            )
        )
        s.commit()
    return truth


def _count(settings: Settings, model: type, *where: object) -> int:
    with make_sessionmaker(make_engine(settings.url))() as s:
        return int(s.scalar(select(func.count()).select_from(model).where(*where)) or 0)


def test_reanalysis_is_staged_resumable_and_confirmed_without_webhooks(api: Api, settings: Settings) -> None:
    truth = _fleet_with_old_results(api, settings)
    trend = api.get("/api/v1/actuators/EMA-0001/trend").json()
    assert trend["analysis_version"] == ["1"] * N_TESTS and trend["analysis_versions"] == {"1": N_TESTS}
    engine = make_engine(settings.url)
    sessions = make_sessionmaker(engine)
    selection = Selection(actuator_ids=("EMA-0001",))
    with sessions() as s:
        ids = pending_tests(s, selection)
    assert len(ids) == N_TESTS

    # Killed after the first batch: a restart does the rest, and a batch done twice adds nothing.
    first = batches(ids, 3)[0]
    assert analyze_batch(settings.url, first).written == 3
    assert analyze_batch(settings.url, first).written == 0
    with sessions() as s:
        rest = pending_tests(s, selection)
    assert rest == ids[3:]
    stats = run(settings.url, rest, workers=0, batch_size=3)
    assert (stats.tests, stats.written) == (N_TESTS - 3, N_TESTS - 3)
    assert _count(settings, Reanalysis) == N_TESTS
    with sessions() as s:
        assert pending_tests(s, selection) == []

    # Staged, not in force: the trend and the status are still the old method's.
    assert api.get("/api/v1/actuators/EMA-0001/trend").json()["analysis_versions"] == {"1": N_TESTS}
    assert api.get("/api/v1/actuators/EMA-0001").json()["status"] == "alarm"

    done = confirm(sessions, settings, selection)
    assert (done.actuators, done.tests) == (1, N_TESTS)
    a = api.get("/api/v1/actuators/EMA-0001").json()
    assert a["status"] == "ok" and a["open_alarms"] == 1  # cleared, waiting for its acknowledgement
    alarm = api.get("/api/v1/alarms", params={"actuator_id": "EMA-0001"}).json()["data"][0]
    assert alarm["state"] == "cleared_unacknowledged"
    assert _count(settings, WebhookDelivery) == 0, "history is not re-sent"

    trend = api.get("/api/v1/actuators/EMA-0001/trend").json()
    assert trend["analysis_versions"] == {ANALYSIS_VERSION: N_TESTS}
    assert api.get("/api/v1/actuators/EMA-0001/trend", params={"analysis_version": "1"}).json()["t"] == []
    tests = api.get("/api/v1/actuators/EMA-0001/tests").json()["data"]
    assert {t["analysis"]["analysis_version"] for t in tests} == {ANALYSIS_VERSION}
    one = api.get(f"/api/v1/tests/{tests[0]['test_uid']}").json()
    assert one["analysis_settings"]["acceptance"]["min_fit_percent"] > 0
    # The new results are the upload's own, from the stored float32 signals: within 0.05 std.
    for t in tests:
        old = truth[t["test_uid"]]
        for k in PARAMS:
            assert abs(t["analysis"]["parameters"][k] - old[k]) < 0.05 * old[f"s_{k}"], (t["test_uid"], k)
    # The old results are kept, one per test; a second confirmation changes nothing.
    assert (
        _count(settings, Reanalysis, Reanalysis.state == "previous", Reanalysis.analysis_version == "1")
        == N_TESTS
    )
    assert confirm(sessions, settings, selection).tests == 0
    assert _count(settings, Alarm) == 1


def test_mixed_versions_are_said_and_filtered(api: Api, settings: Settings) -> None:
    assert (
        api.post("/api/v1/actuators", {"actuator_id": "EMA-0002", "constants": CONSTANTS}).status_code == 201
    )
    for seed in range(3):
        api.upload(make_record(100 + seed, actuator_id="EMA-0002"))
    with make_sessionmaker(make_engine(settings.url))() as s:
        first = s.scalars(select(TestRun).order_by(TestRun.started_at)).first()
        assert first is not None
        first.analysis_version = "1"
        s.commit()
    trend = api.get("/api/v1/actuators/EMA-0002/trend").json()
    assert trend["analysis_version"] == ["1", ANALYSIS_VERSION, ANALYSIS_VERSION]
    assert trend["analysis_versions"] == {"1": 1, ANALYSIS_VERSION: 2}
    only = api.get("/api/v1/actuators/EMA-0002/trend", params={"analysis_version": ANALYSIS_VERSION}).json()
    assert len(only["t"]) == 2 and only["t"] == trend["t"][1:]
    listed = api.get("/api/v1/actuators/EMA-0002/tests", params={"analysis_version": "1"}).json()
    assert listed["count"] == 1
    bad = api.get("/api/v1/actuators/EMA-0002/trend", params={"analysis_version": "1/../x"})
    assert bad.status_code == 422 and "analysis_version" in bad.text


def test_cli_dry_run_stage_and_confirm(
    api: Api, settings: Settings, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    _fleet_with_old_results(api, settings)
    db = ["--db", settings.url]
    assert main(["reanalyze", *db]) == 2
    assert "say which tests: --actuator ID, --since TIME or --all" in capsys.readouterr().err
    assert main(["reanalyze", *db, "--all", "--dry-run"]) == 0
    err = capsys.readouterr().err
    assert f"{N_TESTS} to analyse on 1 actuators" in err and "ms per test" in err and "nothing changed" in err
    assert _count(settings, Reanalysis) == 0
    assert main(["reanalyze", *db, "--since", "2026-01-04", "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert f"staged {N_TESTS - 3} results" in err and "--confirm" in err
    assert main(["reanalyze", *db, "--all", "--workers", "0"]) == 0
    assert "staged 3 results" in capsys.readouterr().err
    assert main(["reanalyze", *db, "--all", "--confirm"]) == 0
    assert f"confirmed {N_TESTS} results" in capsys.readouterr().err
    assert _count(settings, TestRun, TestRun.analysis_version == ANALYSIS_VERSION) == N_TESTS
    assert main(["reanalyze", *db, "--all"]) == 0
    assert "nothing to analyse" in capsys.readouterr().err


def test_dask_local_cluster_reads_and_writes_postgresql(pg_url: str, tmp_path: Path) -> None:
    from distributed import LocalCluster
    from fastapi.testclient import TestClient

    from backend.app import create_app
    from backend.auth import create_key

    truncate_all(pg_url)
    settings = Settings(data_dir=tmp_path, database_url=pg_url, analysis_workers=0)
    app = create_app(settings)
    with TestClient(app) as client, app.state.sessions() as s:
        key = create_key(s, "admin")
        s.commit()
        h = {"Authorization": f"Bearer {key}", "Content-Type": "application/json"}
        client.post("/api/v1/actuators", json={"actuator_id": "EMA-0001", "constants": CONSTANTS}, headers=h)
        import json

        for seed in range(4):
            assert (
                client.post("/api/v1/tests", content=json.dumps(make_record(seed)), headers=h).status_code
                == 201
            )
    sessions = make_sessionmaker(make_engine(pg_url))
    with sessions() as s:
        s.execute(update(TestRun).values(analysis_version="1"))
        s.commit()
        ids = pending_tests(s, Selection(everything=True))
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address=None,
    ) as cluster:
        stats = run(pg_url, ids, scheduler=cluster.scheduler_address, batch_size=2)
    assert (stats.tests, stats.written, stats.batches, stats.workers) == (4, 4, 2, 2)
    assert stats.runner.startswith("dask tcp://")
    with sessions() as s:
        assert pending_tests(s, Selection(everything=True)) == []
        assert s.scalar(select(func.count()).select_from(Reanalysis)) == 4


def test_a_stored_test_the_method_cannot_compute_is_staged_refused_and_the_others_go_on(
    api: Api, settings: Settings, monkeypatch: pytest.MonkeyPatch
) -> None:
    from backend.reanalysis import engine as engine_module

    assert (
        api.post("/api/v1/actuators", {"actuator_id": "EMA-0003", "constants": CONSTANTS}).status_code == 201
    )
    for seed in range(3):
        assert api.upload(make_record(200 + seed, actuator_id="EMA-0003")).status_code == 201
    with make_sessionmaker(make_engine(settings.url))() as s:
        s.execute(update(TestRun).values(analysis_version="1"))
        s.commit()
        ids = pending_tests(s, Selection(actuator_ids=("EMA-0003",)))
    real = engine_module.analyze
    calls = {"n": 0}

    def analyze(*args: object, **kwargs: object) -> object:
        calls["n"] += 1
        if calls["n"] == 2:  # the second test of the batch: as numpy's LinAlgError (a ValueError)
            raise ValueError("Singular matrix")
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(engine_module, "analyze", analyze)
    stats = analyze_batch(settings.url, ids)
    assert stats.analysed == 3 and stats.written == 3
    with make_sessionmaker(make_engine(settings.url))() as s:
        rows = {r.test_pk: r for r in s.scalars(select(Reanalysis).where(Reanalysis.test_pk.in_(ids)))}
    assert set(rows) == set(ids)
    refused = [pk for pk, r in rows.items() if not r.accepted]
    assert len(refused) == 1
    r = rows[refused[0]]
    assert r.reasons == ["the record cannot be analysed: Singular matrix"]
    assert r.p_R is None and r.fit_overall is None
    assert all(rows[pk].accepted and rows[pk].p_R is not None for pk in rows if pk != refused[0])

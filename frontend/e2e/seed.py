"""Seed a fresh SQLite database for the dashboard's end-to-end tests, through the real pipeline.

Run: ``.venv/bin/python frontend/e2e/seed.py DB_PATH KEYS_JSON``. Six actuators with different
health stories are registered and fed simulated perturbation tests (simulated with the common
model, uploaded over the real API, analysed by SRIV, assessed against a baseline):

* EMA-0001 healthy; EMA-0002 friction rising into alarm; EMA-0003 winding drifting to watch;
* EMA-0004 a baseline still forming (status unknown); EMA-0005 healthy with one refused test;
* EMA-0006 re-baselined after maintenance (the baseline change is marked in its trend).

EMA-0005 is tested at temperatures from -10 to 60 C (its trend draws the temperature and the
values referred to 20 C). EMA-0001..0003 are of one model and EMA-0005..0006 of another (the
fleet page's like units); EMA-0004 has none, so its status stays "no baseline".

EMA-0001 also has six closed-loop identification tests (``ema.loop/1``, the section 4.1
experiment on the simulator): a baseline of five and one judged against it (the loop card).

Writes a JSON file with a maintainer, a viewer and a gateway key and what the tests should see.
"""

from __future__ import annotations

import json
import sys
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from fastapi.testclient import TestClient  # noqa: E402

from actuator.control.loop_experiment import LoopExperiment, run_loop_experiment  # noqa: E402
from actuator.identification.perturbation import run_test  # noqa: E402
from actuator.identification.records import loop_record, record_from_trajectory  # noqa: E402
from actuator.model.params import REFERENCE, PhysicalParams  # noqa: E402
from actuator.model.thermal import at_temperature  # noqa: E402
from backend.app import create_app  # noqa: E402
from backend.auth import create_key  # noqa: E402
from backend.config import Settings  # noqa: E402

CONSTANTS = {"amplifier_gain": 1.0, "gear_ratio": 10.0, "screw_lead_m": 0.005}
T0 = datetime(2026, 9, 1, 6, 0, tzinfo=UTC)

L5, L7 = "EMA-L5-24V", "EMA-L7-28V"
ACTUATORS = [
    ("EMA-0001", "left aileron, tail 42", {"aircraft": "G-ABCD"}, L5),
    ("EMA-0002", "right aileron, tail 42", {"aircraft": "G-ABCD"}, L5),
    ("EMA-0003", "elevator, tail 17", {"aircraft": "G-EFGH"}, L5),
    ("EMA-0004", "rudder, tail 17", {"aircraft": "G-EFGH"}, None),
    ("EMA-0005", "spoiler 2, tail 8", {"aircraft": "G-IJKL"}, L7),
    ("EMA-0006", "flap drive, tail 8", {"aircraft": "G-IJKL"}, L7),
]
# EMA-0005's winding temperatures [C], one per test (seeded: the same every run).
TEMPERATURES = [round(float(t), 1) for t in np.random.default_rng(5).uniform(-10.0, 60.0, 12)]


def record(
    actuator_id: str,
    day: int,
    seed: int,
    duration_s: float = 4.0,
    temperature_c: float | None = None,
    **scale: float,
) -> dict[str, Any]:
    p = REFERENCE.scaled(**scale) if scale else REFERENCE
    if temperature_c is not None:  # the plant at that temperature; the record says which
        p = PhysicalParams(**at_temperature(p.as_dict(), temperature_c))
    when = T0 + timedelta(days=day)
    return record_from_trajectory(
        run_test(p, seed=seed, duration_s=duration_s),
        1000.0,
        actuator_id=actuator_id,
        started_at=when,
        temperature_c=temperature_c,
    )


LOOP_TESTS = 6


def loop_test(actuator_id: str, day: int, seed: int) -> dict[str, Any]:
    """A 4 s closed-loop identification record of the reference actuator (ideal current loop)."""
    rec = run_loop_experiment(experiment=LoopExperiment(duration_s=4.0), seed=seed, current_loop_hz=None)
    return loop_record(
        rec.demand,
        rec.x,
        rec.rate_hz,
        rec.force_per_unit,
        x_ref=rec.x_ref,
        actuator_id=actuator_id,
        started_at=T0 + timedelta(days=day, hours=2),
        gear_ratio=CONSTANTS["gear_ratio"],
        screw_lead_m=CONSTANTS["screw_lead_m"],
    )


def main(db: Path, keys_out: Path) -> int:
    t_start = time.perf_counter()
    settings = Settings(data_dir=db.parent, database_url=f"sqlite:///{db}", analysis_workers=0)
    app = create_app(settings)
    with TestClient(app) as client:
        with app.state.sessions() as session:
            keys = {
                role: create_key(session, role, f"e2e {role}") for role in ("maintainer", "viewer", "gateway")
            }
            session.commit()
        hm = {"Authorization": f"Bearer {keys['maintainer']}"}
        hg = {"Authorization": f"Bearer {keys['gateway']}", "Content-Type": "application/json"}

        def upload(rec: dict[str, Any]) -> dict[str, Any]:
            r = client.post("/api/v1/tests", content=json.dumps(rec), headers=hg)
            assert r.status_code == 201, r.text
            out: dict[str, Any] = r.json()
            return out

        for aid, name, tags, model in ACTUATORS:
            body = {"actuator_id": aid, "name": name, "constants": CONSTANTS, "tags": tags}
            if model is not None:
                body["model"] = model
            r = client.post("/api/v1/actuators", json=body, headers=hm)
            assert r.status_code == 201, r.text

        seed = 1000
        n = 24
        for day in range(n):  # EMA-0001: healthy
            seed += 1
            upload(record("EMA-0001", day, seed))
        for day in range(n):  # EMA-0002: friction rising from day 8 to +30 % on the last day
            seed += 1
            d = 1.0 + max(0, day - 8) * 0.30 / (n - 1 - 8)
            upload(record("EMA-0002", day, seed, D=d))
        for day in range(n):  # EMA-0003: winding degrading slowly (R, L up to +8 %)
            seed += 1
            s = 1.0 + max(0, day - 8) * 0.08 / (n - 1 - 8)
            upload(record("EMA-0003", day, seed, R=s, L=s))
        for day in range(3):  # EMA-0004: new, baseline forming
            seed += 1
            upload(record("EMA-0004", n - 3 + day, seed))
        for day in range(12):  # EMA-0005: healthy, one refused test (too short to estimate)
            seed += 1
            short = 0.05 if day == 9 else 4.0
            upload(record("EMA-0005", 2 * day, seed, duration_s=short, temperature_c=TEMPERATURES[day]))
        for day in range(10):  # EMA-0006: friction +25 %, then maintenance, re-baseline, healthy
            seed += 1
            upload(record("EMA-0006", day, seed, D=1.25 if day >= 6 else 1.0))
        since = (T0 + timedelta(days=10)).isoformat()
        r = client.post(
            "/api/v1/actuators/EMA-0006/baselines",
            json={"reason": "brake adjusted, ballscrew relubricated", "since": since},
            headers=hm,
        )
        assert r.status_code == 201, r.text
        for day in range(10, n):
            seed += 1
            upload(record("EMA-0006", day, seed, D=1.02))
        for day in range(LOOP_TESTS):  # EMA-0001: closed-loop tests, healthy
            seed += 1
            r = client.post(
                "/api/v1/loop-tests", content=json.dumps(loop_test("EMA-0001", day, seed)), headers=hg
            )
            assert r.status_code == 201 and r.json()["accepted"], r.text

        fleet = client.get("/api/v1/actuators", params={"limit": 100}, headers=hm).json()
        alarms = client.get("/api/v1/alarms", params={"limit": 100}, headers=hm).json()
    expect = {a["actuator_id"]: a["status"] for a in fleet["data"]}
    out = {
        "keys": keys,
        "status": expect,
        "alarms": [
            {k: a[k] for k in ("alarm_id", "actuator_id", "state", "severity")} for a in alarms["data"]
        ],
        "tests": {a["actuator_id"]: a["tests_count"] for a in fleet["data"]},
        "loop_tests": {"EMA-0001": LOOP_TESTS},
        "temperatures": {"EMA-0005": TEMPERATURES},
        "models": {"EMA-0001": L5, "EMA-0002": L5, "EMA-0003": L5, "EMA-0005": L7, "EMA-0006": L7},
    }
    keys_out.write_text(json.dumps(out, indent=2))
    print(f"seeded {db} in {time.perf_counter() - t_start:.1f} s: {expect}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]).resolve(), Path(sys.argv[2])))

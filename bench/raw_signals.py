"""Raw signals of a long test over HTTP: JSON (streamed), NPY and the decimated view.

A 1M-sample test (u, i, w, x; refused, so no model columns) is stored directly in a scratch
SQLite database, the backend runs in a thread on a loopback port, and each form is fetched
once: its time to the first byte and to the last, and its size. The NPY answer is checked
against the stored float32 samples, the envelope of the decimated view against every sample.

    .venv/bin/python -m bench.raw_signals [--samples 1000000]
"""

from __future__ import annotations

import argparse
import io
import tempfile
import time
import uuid
from datetime import UTC, datetime
from pathlib import Path

import httpx
import numpy as np

from backend.auth import create_key
from backend.config import Settings
from backend.server_thread import ServerThread
from backend.storage import pack_signals
from db.migrate import upgrade
from db.models import Actuator, TestRun
from db.session import make_engine, make_sessionmaker


def _store(url: str, n: int) -> tuple[str, str, dict[str, np.ndarray]]:
    rng = np.random.default_rng(1)
    signals = {k: rng.standard_normal(n).astype(np.float32) for k in ("u", "i", "w", "x")}
    signals["i"][n // 3] = 1e3  # a spike
    engine = make_engine(url)
    upgrade(engine)
    uid = str(uuid.uuid4())
    with make_sessionmaker(engine)() as session:
        key = create_key(session, "viewer")
        a = Actuator(actuator_id="EMA-LONG", amplifier_gain=1.0, gear_ratio=10.0, screw_lead_m=0.005)
        session.add(a)
        session.flush()
        blob = pack_signals({k: v.astype(np.float64) for k, v in signals.items()})
        run = TestRun(
            test_uid=uid,
            actuator_pk=a.id,
            started_at=datetime.now(UTC),
            digest="0" * 64,
            sample_rate_hz=1000.0,
            n_samples=n,
            raw=blob,
            raw_bytes=len(blob),
            accepted=False,
        )
        session.add(run)
        session.commit()
    engine.dispose()
    return key, uid, signals


def _fetch(client: httpx.Client, path: str, **params: object) -> tuple[float, float, bytes]:
    t0 = time.perf_counter()
    with client.stream("GET", path, params=params) as r:
        r.raise_for_status()
        chunks = r.iter_bytes()
        first = next(chunks)
        t_first = time.perf_counter() - t0
        body = first + b"".join(chunks)
    return t_first, time.perf_counter() - t0, body


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=1_000_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{Path(tmp) / 'raw.db'}"
        key, uid, signals = _store(url, args.samples)
        settings = Settings(data_dir=Path(tmp), database_url=url, analysis_workers=0)
        with (
            ServerThread(settings) as base,
            httpx.Client(base_url=base, headers={"Authorization": f"Bearer {key}"}, timeout=300) as client,
        ):
            path = f"/api/v1/tests/{uid}/raw"
            print(f"raw signals of a {args.samples:,}-sample test (u, i, w, x):")
            forms: list[tuple[str, dict[str, object]]] = [
                ("json", {}), ("npy", {"format": "npy"}), ("max_points=2000", {"max_points": 2000})
            ]  # fmt: skip
            for label, params in forms:
                first, total, body = _fetch(client, path, **params)
                print(
                    f"  {label:16s} first byte {first:6.2f} s  all {total:6.2f} s  {len(body) / 1e6:8.2f} MB"
                )
                if label == "npy":
                    table = np.load(io.BytesIO(body))
                    assert all(np.array_equal(table[k], v) for k, v in signals.items()), (
                        "npy = stored float32"
                    )
                if label.startswith("max"):
                    import json

                    d = json.loads(body)
                    size, n = d["bucket_samples"], args.samples
                    for k, v in signals.items():
                        lo, hi = np.repeat(d[f"{k}_min"], size)[:n], np.repeat(d[f"{k}_max"], size)[:n]
                        assert np.all(lo <= v) and np.all(v <= hi), k
            print("  checks: npy equals the stored float32; the envelope holds every sample")


if __name__ == "__main__":
    main()

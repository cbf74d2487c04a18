"""How long reading one ``ema.test/1`` record takes: the fast reader against the full model.

Run: ``.venv/bin/python bench/records.py``. A 4 s, 1 kHz record (16,000 samples, ~310 kB of
JSON), median of repeated reads on one core: ``json.loads`` + the pydantic model checking every
sample (how ``ema analyze`` read records before), orjson + the same model, and the fast reader
(`actuator.identification.record_parser`: orjson, one numpy conversion per signal, the model for
the structure) that the CLI, the gateway and the backend use. Target: <= 2 ms per record.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import orjson

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from actuator.identification.perturbation import run_test
from actuator.identification.record_parser import parse_record_bytes, signal_arrays
from actuator.identification.records import record_from_trajectory
from actuator.model.params import REFERENCE
from contract.record import validate_record


def _median_ms(fn: Callable[[], object], repeat: int = 200) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main() -> int:
    body = orjson.dumps(record_from_trajectory(run_test(REFERENCE, seed=1), 1000.0))

    def old() -> object:
        rec = validate_record(json.loads(body))
        return [np.asarray([np.nan if v is None else v for v in getattr(rec.signals, k)]) for k in "uiw"]

    def orjson_full() -> object:
        rec = validate_record(orjson.loads(body))
        return [np.asarray([np.nan if v is None else v for v in getattr(rec.signals, k)]) for k in "uiw"]

    def fast() -> object:
        return signal_arrays(parse_record_bytes(body))

    print(f"one record: {len(body) / 1e3:.0f} kB of JSON, 4 signals x 4,000 samples")
    rows = [
        ("json.loads + model per sample + lists to arrays", old),
        ("orjson + model per sample + lists to arrays", orjson_full),
        ("fast reader (orjson, numpy per signal, model for the structure)", fast),
    ]
    results = {label: _median_ms(fn, 30 if fn is old else 200) for label, fn in rows}
    for label, ms in results.items():
        print(f"  {label:<66}{ms:>7.2f} ms")
    ms = results[rows[-1][0]]
    print(f"fast reader: {ms:.2f} ms per record (target <= 2 ms): {'ok' if ms <= 2.0 else 'MISSED'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

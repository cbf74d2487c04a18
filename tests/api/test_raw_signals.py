"""Raw signals: streamed JSON, binary NPY and the min/max view, against the uploaded samples."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from backend.raw_signals import CHUNK, RawSignals, decimated, json_chunks, npy_bytes
from tests.api.conftest import Api, make_record


def _sent(rec: dict[str, object], k: str) -> np.ndarray:
    signals = rec["signals"]
    assert isinstance(signals, dict)
    return np.array([np.nan if v is None else v for v in signals[k]], dtype=np.float32)


@pytest.fixture
def uploaded(api: Api) -> dict[str, object]:
    rec = make_record(3)
    rec["signals"]["i"][100] += 50.0  # a spike that a decimated plot must keep  # type: ignore[index]
    assert api.upload(rec).status_code == 201
    return rec


def test_npy_is_the_stored_float32_exactly(api: Api, uploaded: dict[str, object]) -> None:
    r = api.get(f"/api/v1/tests/{uploaded['test_uid']}/raw", params={"format": "npy"})
    assert r.status_code == 200 and r.headers["content-type"] == "application/x-npy"
    table = np.load(io.BytesIO(r.content), allow_pickle=False)
    assert table.dtype.names == ("t", "u", "i", "w", "x", "model_i", "model_w")
    assert table.dtype["t"] == np.dtype("<f8") and table.dtype["u"] == np.dtype("<f4")
    for k in ("u", "i", "w", "x"):
        np.testing.assert_array_equal(table[k], _sent(uploaded, k), err_msg=k)
    assert np.array_equal(table["t"], np.arange(len(table)) / 1000.0)
    as_json = api.get(f"/api/v1/tests/{uploaded['test_uid']}/raw").json()
    for k in table.dtype.names:
        np.testing.assert_array_equal(np.asarray(as_json[k], dtype=np.float64), table[k].astype(np.float64))


def test_the_decimated_envelope_contains_every_sample(api: Api, uploaded: dict[str, object]) -> None:
    r = api.get(f"/api/v1/tests/{uploaded['test_uid']}/raw", params={"max_points": 300})
    assert r.status_code == 200
    d = r.json()
    n = d["n_samples"]
    size = d["bucket_samples"]
    assert n == len(_sent(uploaded, "u")) and len(d["t"]) <= 300 and size == -(-n // 300)
    for k in ("u", "i", "w", "x"):
        x = _sent(uploaded, k).astype(np.float64)
        lo = np.repeat(d[f"{k}_min"], size)[:n]
        hi = np.repeat(d[f"{k}_max"], size)[:n]
        assert np.all(lo <= x) and np.all(x <= hi), k
        # and it is tight: each bound is a sample of its bucket
        assert set(d[f"{k}_max"]) <= set(x.tolist()) and set(d[f"{k}_min"]) <= set(x.tolist())
    assert max(d["i_max"]) == float(_sent(uploaded, "i")[100]), "the spike survives"
    assert d["t"][1] == pytest.approx(size / 1000.0)
    assert api.get(f"/api/v1/tests/{uploaded['test_uid']}/raw", params={"max_points": 1}).status_code == 422


def _raw(columns: dict[str, list[float]]) -> RawSignals:
    return RawSignals(
        "uid", "EMA-1", 1000.0, {k: np.asarray(v, dtype=np.float64) for k, v in columns.items()}
    )


def test_missing_samples_are_null_in_json_and_nan_in_npy() -> None:
    n = CHUNK + 5  # more than one chunk
    u = np.linspace(-1, 1, n)
    u[[3, CHUNK + 1]] = np.nan
    raw = _raw({"t": list(np.arange(n) / 1000.0), "u": list(u)})
    doc = json.loads(b"".join(json_chunks(raw)))
    assert doc["test_uid"] == "uid" and doc["sample_rate_hz"] == 1000.0
    assert len(doc["u"]) == n and doc["u"][3] is None and doc["u"][CHUNK + 1] is None
    assert doc["u"][CHUNK + 2] == pytest.approx(u[CHUNK + 2])
    table = np.load(io.BytesIO(npy_bytes(raw)))
    assert np.isnan(table["u"][[3, CHUNK + 1]]).all() and np.isfinite(table["u"]).sum() == n - 2
    d = decimated(_raw({"t": [0.0, 0.001, 0.002, 0.003], "u": [np.nan, np.nan, 1.0, -2.0]}), 2)
    assert d["u_min"] == [None, -2.0] and d["u_max"] == [None, 1.0]
    few = decimated(_raw({"t": [0.0, 0.001], "u": [1.0, 2.0]}), 100)
    assert few["bucket_samples"] == 1 and few["u_min"] == few["u_max"] == [1.0, 2.0]

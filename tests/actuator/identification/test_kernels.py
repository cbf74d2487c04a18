"""The compiled passes against numpy and scipy computing the same thing the plain way.

Oracles: ``scipy.signal.lfilter`` for the recursions, numpy products, cumulative sums, variances
and extremes; and the generic SRIV pass against the one specialised for the analysis' model.
Random data with missing samples where the kernel takes them; tolerances are rounding (1e-12
relative) except where a sum of 4,000 terms is reassociated (1e-10).
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from actuator.identification import kernels

RNG_SEED = 20261224


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(RNG_SEED)


def test_allpole_is_lfilter(rng: np.random.Generator) -> None:
    x = rng.standard_normal((3, 500))
    for a in (np.array([-0.8]), np.array([-1.6, 0.7]), np.array([-2.1, 1.5, -0.35])):
        expected = signal.lfilter([1.0], np.r_[1.0, a], x, axis=1)
        assert_allclose(kernels.allpole(x, a), expected, rtol=0, atol=1e-12 * np.abs(expected).max())


def test_model_pass_is_the_filters_and_products(rng: np.random.Generator) -> None:
    n = 1500
    inputs = rng.standard_normal((2, n))
    y = rng.standard_normal((2, n))
    observed = rng.random((2, n)) > 0.05
    a1, a2 = -1.7, 0.75
    b = rng.standard_normal((2, 2, 2))
    yhat, resid, lags, gram, lag_resid, stats = kernels.model_pass(
        a1, a2, b, inputs, np.where(observed, y, 0.0), observed, True
    )
    den = [1.0, a1, a2]
    v = signal.lfilter([1.0], den, inputs, axis=1)
    w = signal.lfilter([1.0], den, v, axis=1)
    expected = np.zeros((2, n))
    for m in range(2):
        for j in range(2):
            expected[j] += signal.lfilter([0.0, b[m, j, 0], b[m, j, 1]], [1.0], v[m])
    assert_allclose(yhat, expected, rtol=0, atol=1e-12 * np.abs(expected).max())
    r = np.where(observed, y - expected, 0.0)
    assert_allclose(resid, r, rtol=0, atol=1e-11)

    def lagged(x: np.ndarray, k: int) -> np.ndarray:
        return np.r_[np.zeros(k), x[:-k]]

    L = np.vstack(
        [
            row
            for m in range(2)
            for row in (lagged(w[m], 2), lagged(w[m], 3), lagged(w[m], 4), lagged(v[m], 1), lagged(v[m], 2))
        ]
    )
    assert_allclose(lags, L, rtol=0, atol=1e-12 * np.abs(L).max())
    for j in range(2):
        assert_allclose(gram[j], (L * observed[j]) @ L.T, rtol=1e-10)
    assert_allclose(lag_resid, L @ r.T, rtol=1e-10, atol=1e-10 * np.abs(L @ r.T).max())
    assert_allclose(stats[:, 0], observed.sum(axis=1))
    assert_allclose(stats[:, 1], r.sum(axis=1), rtol=1e-10)
    assert_allclose(stats[:, 2], (r**2).sum(axis=1), rtol=1e-10)


def test_products_with_and_without_weights(rng: np.random.Generator) -> None:
    x, z = rng.standard_normal((4, 1000)), rng.standard_normal((3, 1000))
    weight = rng.random(1000)
    assert_allclose(kernels.products(x, z, np.empty(0)), x @ z.T, rtol=1e-10)
    assert_allclose(kernels.products(x, z, weight), (x * weight) @ z.T, rtol=1e-10)
    assert_allclose(kernels.gram(x, np.empty(0)), x @ x.T, rtol=1e-10)
    assert_allclose(kernels.gram(x, weight), (x * weight) @ x.T, rtol=1e-10)


@pytest.mark.parametrize(("n", "span"), [(800, 9), (5, 9), (10, 9)])
def test_score_sums_are_moving_sums_of_the_score(rng: np.random.Generator, n: int, span: int) -> None:
    """Also for a record no longer than the window."""
    C = rng.standard_normal((2, 4, 5))
    lags = rng.standard_normal((5, n))
    resid = rng.standard_normal((2, n))
    weights = np.array([2.0, 0.5])
    g = sum(weights[j] * (C[j] @ lags) * resid[j] for j in range(2))
    padded = np.hstack([np.zeros((4, span + 1)), g, np.zeros((4, span))])
    cs = np.cumsum(padded, axis=1)
    expected = cs[:, span + 1 :] - cs[:, : -(span + 1)]  # h(k) = g(k) + .. + g(k - span)
    got = kernels.score_sums(C, lags, resid, weights, span)
    assert got.shape == (4, n + span)
    assert_allclose(got, expected, rtol=0, atol=1e-10 * np.abs(expected).max())


def test_variances_over_the_observed_samples(rng: np.random.Generator) -> None:
    x, y = rng.standard_normal((2, 700)) + 3.0, rng.standard_normal((2, 700))
    observed = rng.random((2, 700)) > 0.1
    observed[1, :] = False  # a row with nothing observed has variance 0
    for j, want in ((0, np.var(x[0][observed[0]])), (1, 0.0)):
        assert kernels.observed_var(x, observed)[j] == pytest.approx(want, rel=1e-12, abs=0)
    assert kernels.residual_var(x, y, observed)[0] == pytest.approx(
        np.var((x[0] - y[0])[observed[0]]), rel=1e-12
    )


def test_signal_summary_is_numpy_on_the_finite_samples(rng: np.random.Generator) -> None:
    x = np.round(rng.standard_normal(2000), 1)  # repeated values at the extremes
    x[[5, 6, 7, 100]] = np.nan
    x[[50, 900, 901, 902, 903, 904]] = np.nan
    x[[20, 21]] = [np.inf, -np.inf]
    s = kernels.signal_summary(x)
    finite = x[np.isfinite(x)]
    assert s[:5].tolist() == [10, 2, 5, 900, finite.size]
    assert s[5] == finite.min() and s[6] == finite.max()
    assert s[7] == np.count_nonzero(finite == finite.min()) and s[8] == np.count_nonzero(
        finite == finite.max()
    )
    assert s[9] == pytest.approx(finite.mean(), rel=1e-12)
    assert s[10] == pytest.approx(finite.var(), rel=1e-12)
    empty = kernels.signal_summary(np.full(3, np.nan))
    assert empty[:5].tolist() == [3, 0, 3, 0, 0] and np.isnan(empty[5:7]).all()


def test_window_products_are_the_lag_matrix_gram(rng: np.random.Generator) -> None:
    n, pad = 600, 3
    padded = np.hstack([np.zeros((3, pad)), rng.standard_normal((3, n))])
    series = np.array([0, 1, 1, 2, 2])
    offset = np.array([pad, pad - 1, pad - 2, pad, pad - 3])
    K = np.vstack([padded[s, o : o + n] for s, o in zip(series, offset, strict=True)])
    first, second = np.triu_indices(5)
    weight = (rng.random(n) > 0.2).astype(float)
    got = kernels.window_products(padded, series, offset, n, first, second, np.empty(0))
    assert_allclose(got, (K @ K.T)[first, second], rtol=1e-10)
    got = kernels.window_products(padded, series, offset, n, first, second, weight)
    assert_allclose(got, ((K * weight) @ K.T)[first, second], rtol=1e-10)


def test_the_sriv_pass_is_its_filters(rng: np.random.Generator) -> None:
    """The pass specialised for the analysis' model and the generic one against lfilter."""
    n = 900
    u = rng.standard_normal(n)
    y = rng.standard_normal((2, n))
    observed = rng.random((2, n)) > 0.03
    measured = np.where(observed, y, 0.0)
    a, b = np.array([-1.6, 0.68]), rng.standard_normal((2, 2))
    den = np.r_[1.0, a]
    v = signal.lfilter([1.0], den, u)
    x = np.vstack([signal.lfilter(np.r_[0.0, b[j]], [1.0], v) for j in range(2)])
    filled = np.where(observed, y, x)  # the missing samples from the auxiliary model
    expected = np.zeros((5, n + 2))
    expected[0, 2:] = v
    for j in range(2):
        expected[1 + 2 * j, 2:] = signal.lfilter(np.r_[0.0, b[j]], [1.0], signal.lfilter([1.0], den, v))
        expected[2 + 2 * j, 2:] = signal.lfilter([1.0], den, filled[j])
    want_var = [np.var((y[j] - x[j])[observed[j]]) for j in range(2)]
    for name in ("sriv_pass", "_sriv_pass_any"):
        padded = np.zeros((5, n + 2))
        if name == "sriv_pass":
            noise_var = kernels.sriv_pass(u, measured, observed, a, b, 1, padded)
        else:
            noise_var = kernels.residual_var(
                filled, *kernels._sriv_pass_any(u, measured, observed, a, b, 1, padded)[:1], observed
            )
        assert_allclose(padded, expected, rtol=0, atol=1e-11 * np.abs(expected).max(), err_msg=name)
        assert_allclose(noise_var, want_var, rtol=1e-10, err_msg=name)


def test_strided_records_use_the_compiled_passes_as_they_are() -> None:
    """Columns of a table (strided views) give the same analysis as contiguous arrays, without a
    compilation for another memory layout (seconds each, at the first such record)."""
    from actuator.identification.analysis import analyze
    from actuator.identification.perturbation import run_test
    from actuator.model.params import REFERENCE

    test = run_test(REFERENCE, rate_hz=1000.0, seed=7)
    contiguous = analyze(test.u, test.i, test.w, 1000.0)
    compiled = {
        name: len(getattr(kernels, name).signatures) for name in ("model_pass", "sriv_pass", "signal_summary")
    }
    table = np.column_stack([test.u, test.i, test.w])  # columns of a C array: stride of 3 samples
    strided = analyze(table[:, 0], table[:, 1], table[:, 2], 1000.0)
    assert strided.parameters == contiguous.parameters and strided.std == contiguous.std
    assert {name: len(getattr(kernels, name).signatures) for name in compiled} == compiled

"""Perturbation signals (actuator.identification.signals): band-limited noise and PRBS.

Oracles: the requested RMS and offset, Welch's power spectral density (scipy.signal.welch), and the
closed-form properties of a maximum-length sequence (balance and two-valued autocorrelation).
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from actuator.identification.signals import band_limited_noise, prbs


def test_band_limited_noise_is_deterministic_for_a_seed() -> None:
    a = band_limited_noise(3000, 1000.0, 100.0, 2.0, seed=7, offset=1.0)
    b = band_limited_noise(3000, 1000.0, 100.0, 2.0, seed=7, offset=1.0)
    assert_allclose(a, b, rtol=0, atol=0)


def test_band_limited_noise_differs_between_seeds() -> None:
    a = band_limited_noise(3000, 1000.0, 100.0, 2.0, seed=7)
    b = band_limited_noise(3000, 1000.0, 100.0, 2.0, seed=8)
    # Independent realisations: their correlation is ~N(0, 1/n), far from 1.
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.2


@pytest.mark.parametrize("amplitude", [0.1, 2.0, 5.0])
@pytest.mark.parametrize("offset", [0.0, 2.0, -1.5])
def test_band_limited_noise_has_the_requested_rms_and_offset(amplitude: float, offset: float) -> None:
    u = band_limited_noise(4000, 1000.0, 100.0, amplitude, seed=3, offset=offset)
    assert u.shape == (4000,)
    assert u.mean() == pytest.approx(offset, abs=1e-12 * max(1.0, amplitude))
    assert u.std() == pytest.approx(amplitude, rel=1e-12)
    assert np.sqrt(np.mean((u - offset) ** 2)) == pytest.approx(amplitude, rel=1e-12)


@pytest.mark.parametrize(("rate_hz", "bandwidth_hz"), [(1000.0, 100.0), (2000.0, 50.0), (1000.0, 300.0)])
def test_band_limited_noise_power_lies_below_the_bandwidth(rate_hz: float, bandwidth_hz: float) -> None:
    u = band_limited_noise(20000, rate_hz, bandwidth_hz, 1.0, seed=11, offset=3.0)
    f, pxx = signal.welch(u - 3.0, fs=rate_hz, nperseg=1024)
    total = pxx.sum()
    # A 4th-order Butterworth leaves ~1 % of the power above 1.5 x its cut-off.
    assert pxx[f <= 1.5 * bandwidth_hz].sum() > 0.95 * total
    # ...and is flat inside the band: about half of the power lies below half the bandwidth
    # (0.49 for an ideal Butterworth; Welch's estimate of 20000 samples is within a few %).
    assert 0.35 < pxx[f <= 0.5 * bandwidth_hz].sum() / total < 0.65


def test_band_limited_noise_starts_without_a_filter_transient() -> None:
    # The warm-up is dropped: the first tenth of the record has the same RMS as the rest
    # (4000 samples of ~20 correlated samples each: about 20 independent values per tenth,
    # so the ratio of RMS values lies well inside 0.5..2).
    u = band_limited_noise(4000, 1000.0, 100.0, 1.0, seed=5)
    ratio = u[:400].std() / u[400:].std()
    assert 0.5 < ratio < 2.0


@pytest.mark.parametrize("bandwidth_hz", [500.0, 600.0, 0.0, -10.0])
def test_band_limited_noise_refuses_a_bandwidth_outside_zero_to_nyquist(bandwidth_hz: float) -> None:
    with pytest.raises(ValueError, match=r"must lie between 0 and Nyquist \(500.0 Hz\)"):
        band_limited_noise(1000, 1000.0, bandwidth_hz, 1.0, seed=0)


def test_prbs_takes_two_levels_around_the_offset() -> None:
    u = prbs(2000, 1.5, seed=2, offset=2.0)
    assert set(np.unique(u).tolist()) == {0.5, 3.5}


def test_prbs_is_a_maximum_length_sequence() -> None:
    # A 10-bit m-sequence has period 1023, 512 ones and 511 zeros, and a circular
    # autocorrelation (of +/-1 levels) of 1023 at lag 0 and -1 at every other lag.
    s = prbs(1023, 1.0, seed=4)
    assert np.count_nonzero(s > 0) == 512
    spectrum = np.fft.fft(s)
    acf = np.real(np.fft.ifft(spectrum * np.conj(spectrum)))
    assert acf[0] == pytest.approx(1023.0, abs=1e-9)
    assert_allclose(acf[1:], -1.0, rtol=0, atol=1e-9)
    # Periodic with period 1023.
    long = prbs(2046, 1.0, seed=4)
    assert_allclose(long[1023:], long[:1023], rtol=0, atol=0)


@pytest.mark.parametrize("divider", [1, 3, 5])
def test_prbs_clock_divider_holds_each_bit(divider: int) -> None:
    n = 600
    u = prbs(n, 1.0, seed=9, clock_divider=divider)
    assert u.size == n
    bits = u.reshape(-1, divider)
    assert np.all(bits == bits[:, :1])
    # The held bits are the undivided sequence.
    assert_allclose(bits[:, 0], prbs(n // divider, 1.0, seed=9), rtol=0, atol=0)


def test_prbs_clock_divider_shapes_the_spectrum_of_a_held_white_sequence() -> None:
    # Holding white +/-1 bits for d samples gives the discrete spectrum
    # S(w) ~ sin^2(w d / 2) / sin^2(w / 2): the fraction of the power below rate/(2 d) follows by
    # numerical integration (about 0.77). Welch over 20000 samples estimates it within ~0.01.
    d, rate = 5, 1000.0
    u = prbs(20000, 1.0, seed=1, clock_divider=d)
    f, pxx = signal.welch(u - u.mean(), fs=rate, nperseg=1000)
    measured = pxx[f <= rate / (2 * d)].sum() / pxx.sum()
    w = np.linspace(1e-9, np.pi, 200001)
    s = np.sin(w * d / 2) ** 2 / np.sin(w / 2) ** 2
    expected = s[w <= np.pi / d].sum() / s.sum()
    assert measured == pytest.approx(expected, abs=0.03)
    assert expected > 0.7  # "mostly below rate / (2 clock_divider)"


def test_prbs_is_deterministic_and_differs_between_seeds() -> None:
    assert_allclose(prbs(500, 1.0, seed=3), prbs(500, 1.0, seed=3), rtol=0, atol=0)
    assert not np.array_equal(prbs(500, 1.0, seed=3), prbs(500, 1.0, seed=4))


def test_prbs_refuses_a_clock_divider_below_one() -> None:
    with pytest.raises(ValueError, match="clock_divider must be at least 1"):
        prbs(100, 1.0, seed=0, clock_divider=0)

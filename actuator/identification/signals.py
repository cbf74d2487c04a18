"""Perturbation signals for the condition-monitoring test: band-limited white noise and PRBS."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import signal

__all__ = ["band_limited_noise", "prbs"]

Array = NDArray[np.float64]


def band_limited_noise(
    n: int,
    rate_hz: float,
    bandwidth_hz: float,
    amplitude: float,
    seed: int,
    offset: float = 0.0,
) -> Array:
    """Gaussian white noise through a 4th-order Butterworth low-pass, scaled to a given RMS.

    Parameters
    ----------
    n : int
        Number of samples.
    rate_hz : float
        Sample rate [Hz].
    bandwidth_hz : float
        -3 dB bandwidth of the low-pass [Hz]; must be below the Nyquist frequency.
    amplitude : float
        Standard deviation of the zero-mean part [V].
    seed : int
        Seed of the generator: the same seed gives the same signal.
    offset : float
        Constant added to the signal [V]; a DC offset keeps the motor turning one way.

    Returns
    -------
    ndarray, shape (n,)
        The signal [V].

    Examples
    --------
    >>> u = band_limited_noise(4000, 1000.0, 100.0, 2.0, seed=1)
    >>> round(float(u.std()), 6)
    2.0
    """
    if not 0 < bandwidth_hz < rate_hz / 2:
        raise ValueError(f"bandwidth {bandwidth_hz} Hz must lie between 0 and Nyquist ({rate_hz / 2} Hz)")
    rng = np.random.default_rng(seed)
    sos = signal.butter(4, bandwidth_hz, fs=rate_hz, output="sos")
    # Filter a longer sequence and drop the start so the filter transient is not in the signal.
    warm = int(4 * rate_hz / bandwidth_hz) + 8
    raw = signal.sosfilt(sos, rng.standard_normal(n + warm))[warm:]
    raw -= raw.mean()
    out: Array = offset + amplitude * raw / raw.std()
    return out


def prbs(n: int, amplitude: float, seed: int, clock_divider: int = 1, offset: float = 0.0) -> Array:
    """Maximum-length pseudo-random binary sequence of levels ``offset +/- amplitude``.

    Parameters
    ----------
    n : int
        Number of samples.
    amplitude : float
        Half the peak-to-peak level [V].
    seed : int
        Selects the initial register state (any seed gives a maximum-length sequence).
    clock_divider : int
        Samples per PRBS bit; the power lies mostly below ``rate / (2 clock_divider)``.
    offset : float
        Constant added to the signal [V].
    """
    if clock_divider < 1:
        raise ValueError("clock_divider must be at least 1")
    nbits = 10
    rng = np.random.default_rng(seed)
    state = rng.integers(0, 2, nbits)
    if not state.any():
        state[0] = 1
    n_bits = -(-n // clock_divider)
    seq, _ = signal.max_len_seq(nbits, state=state, length=n_bits)
    levels = np.repeat(2.0 * seq - 1.0, clock_divider)[:n]
    out: Array = offset + amplitude * levels
    return out

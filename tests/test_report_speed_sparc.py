"""SPARC computes only the spectrum's bins up to fc (metrics.smoothness._low_bins, a chirp
z-transform) instead of the whole zero-padded FFT: the same value as the definition with
the full ``rfft`` (written out again here), to 1e-12, on speed profiles of many lengths,
rates, paddings and cut-offs; the DFT bins themselves against a direct sum."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlfd_cli.metrics import smoothness


def _sparc_full_fft(v: np.ndarray, fs: float, padlevel: int, fc: float,
                    amp_th: float = 0.05) -> float | None:
    """The reference implementation's steps, with the whole rfft (as before)."""
    nfft = 2 ** (math.ceil(math.log2(v.size)) + padlevel)
    spectrum = np.abs(np.fft.rfft(v, nfft))
    if spectrum.max() == 0.0:
        return None
    freq = np.arange(spectrum.size) * (fs / nfft)
    keep = freq <= fc
    freq, spectrum = freq[keep], spectrum[keep] / spectrum.max()
    above = np.flatnonzero(spectrum >= amp_th)
    if above.size == 0 or above[-1] == above[0]:
        return None
    freq, spectrum = freq[above[0]:above[-1] + 1], spectrum[above[0]:above[-1] + 1]
    return -float(np.sum(np.hypot(np.diff(freq) / (freq[-1] - freq[0]), np.diff(spectrum))))


def _profile(rng: np.random.Generator, n: int, fs: float) -> np.ndarray:
    """A speed profile (>= 0): one to five Gaussian sub-movements plus noise."""
    t = np.arange(n) / fs
    bumps = [rng.uniform(0.1, 1.0) * np.exp(-((t - rng.uniform(0, t[-1] + 1e-9))
                                               / rng.uniform(0.05, 2.0)) ** 2)
             for _ in range(int(rng.integers(1, 6)))]
    return np.sum(bumps, axis=0) + rng.uniform(0.0, 0.1) * rng.random(n)


@pytest.mark.parametrize("seed", range(6))
def test_sparc_equals_the_full_fft_definition(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(20):
        n = int(rng.integers(20, 40_000))
        fs = float(rng.choice([100.0, 500.0, 1000.0, 1234.5]))
        padlevel, fc = int(rng.integers(0, 6)), float(rng.choice([3.3, 5.0, 10.0, 20.0]))
        v = _profile(rng, n, fs)
        got, want = smoothness.sparc(v, fs, padlevel, fc), _sparc_full_fft(v, fs, padlevel, fc)
        assert (got is None) == (want is None)
        if want is not None:
            assert got == pytest.approx(want, abs=1e-12)


def test_a_signal_with_negative_values_keeps_the_full_spectrum() -> None:
    """The DC bin is the spectrum's peak only for values >= 0; otherwise every bin is
    computed, as before (here the peak is at 3 Hz, the DC bin is 0)."""
    fs = 1000.0
    v = np.sin(2 * np.pi * 3.0 * np.arange(2000) / fs)
    assert smoothness.sparc(v, fs) == pytest.approx(_sparc_full_fft(v, fs, 4, 10.0),
                                                    abs=1e-12)


def test_low_bins_are_the_dft_by_direct_sum() -> None:
    rng = np.random.default_rng(7)
    v = rng.random(300)
    nfft, last = 4096, 40
    k = np.arange(last + 1)[:, None]
    direct = np.abs(np.exp(-2j * np.pi * k * np.arange(v.size) / nfft) @ v)
    np.testing.assert_allclose(smoothness._low_bins(v, nfft, last), direct,
                               rtol=0, atol=1e-11 * v.sum())

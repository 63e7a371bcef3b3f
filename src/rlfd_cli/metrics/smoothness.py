"""Smoothness of a movement's speed profile: SPARC and LDLJ (speed-based). Conventions:
the package docstring (rlfd_cli.metrics)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from rlfd_cli.metrics.core import (
    MIN_DIMENSIONLESS_JERK,
    FloatArray,
    _times,
    _trapezoid,
    _vector,
    speed_profile,
)


def sparc(
    speed: ArrayLike, fs: float, padlevel: int = 4, fc: float = 10.0, amp_th: float = 0.05
) -> float | None:
    """Spectral arc length (SPARC) of a speed profile, dimensionless, <= 0.

    Balasubramanian, Melendez-Calderon, Roby-Brami & Burdet (2015), "On the analysis of
    movement smoothness", J NeuroEng Rehabil 12:112, as computed by the authors' reference
    implementation (github siva82kb/SPARC, scripts/smoothness.py, ``sparc``):

    1. V(f) = |FFT(speed)| with zero padding to nfft = 2^(ceil(log2 n) + padlevel) points,
       on the frequencies f_k = k fs / nfft; normalised by its maximum (the DC value
       sum(speed) for a speed profile, which is >= 0).
    2. Keep f <= fc (fc_max = 10 Hz by default), then the contiguous range from the first to
       the last bin where the normalised spectrum is >= amp_th (0.05): the adaptive cut-off
       frequency f_c is the last such bin.
    3. SPARC = -sum_k sqrt((Delta f_k / (f_last - f_first))^2 + (Delta V_k)^2), the arc
       length of the normalised spectrum over a frequency axis normalised to [0, 1]; the
       discrete form of -int_0^f_c sqrt((1/f_c)^2 + (dV/df)^2) df.

    Differences from the reference code, in corner cases it does not handle: frequencies
    above fs / 2 are never used (the reference would take mirrored bins when fc > fs / 2),
    and None is returned where it would divide by zero or fail: an all-zero profile, no bin
    <= fc above amp_th, or a selected range of fewer than two bins (e.g. a very short
    movement with padlevel 0).

    Properties the authors require of a smoothness measure (their notebook
    sparc_and_properties.ipynb; monalysa.readthedocs.io "Movement Smoothness"): independent
    of amplitude and duration (here: of amplitude exactly, of duration within the
    resolution of the FFT grid), and decreasing with the number of sub-movements; closer to
    0 is smoother (a Gaussian speed profile gives about -1.41, minimum jerk -1.41, several
    sub-movements more negative values). Segment the profile to one movement and low-pass
    filter it first.

    Args:
        speed: (n,) speed samples (any unit), uniformly sampled. fs: sampling rate in Hz.
        padlevel: zero-padding index (>= 0). fc: maximum cut-off frequency in Hz (> 0).
        amp_th: amplitude threshold of the normalised spectrum (0 < amp_th < 1).
    """
    v = _vector(speed)
    if v.size == 0:
        raise ValueError("speed must have at least one sample")
    if not (fs > 0.0 and math.isfinite(fs)) or not (fc > 0.0 and math.isfinite(fc)):
        raise ValueError(f"fs and fc must be finite and > 0, got fs={fs}, fc={fc}")
    if int(padlevel) != padlevel or padlevel < 0:
        raise ValueError(f"padlevel must be an integer >= 0, got {padlevel}")
    if not 0.0 < amp_th < 1.0:
        raise ValueError(f"amp_th must be in (0, 1), got {amp_th}")
    nfft = 2 ** (math.ceil(math.log2(v.size)) + int(padlevel))
    # the last bin k with k fs / nfft <= fc, as that product rounds (so the same bins as
    # comparing every bin's frequency with fc)
    last = min(nfft // 2, math.floor(fc * nfft / fs))
    while last > 0 and last * (fs / nfft) > fc:
        last -= 1
    while last < nfft // 2 and (last + 1) * (fs / nfft) <= fc:
        last += 1
    if np.all(v >= 0.0) and 4 * (last + 1) < nfft // 2:
        # a speed profile: the peak is the DC bin, sum(v) (|sum v e^{-i..}| <= sum v), and
        # only the bins up to fc are needed: computed alone (_low_bins), not all nfft / 2
        spectrum, peak = _low_bins(v, nfft, last), float(np.sum(v))
    else:
        spectrum = np.abs(np.fft.rfft(v, nfft))  # bins 0 .. nfft/2, i.e. 0 .. fs/2
        peak = float(np.max(spectrum))
        spectrum = spectrum[: last + 1]
    if peak == 0.0:
        return None
    freq = np.arange(spectrum.size) * (fs / nfft)
    spectrum = spectrum / peak
    above = np.flatnonzero(spectrum >= amp_th)
    if above.size == 0 or above[-1] == above[0]:
        return None
    freq = freq[above[0] : above[-1] + 1]
    spectrum = spectrum[above[0] : above[-1] + 1]
    steps = np.hypot(np.diff(freq) / (freq[-1] - freq[0]), np.diff(spectrum))
    return -float(np.sum(steps))


def _low_bins(v: FloatArray, nfft: int, last: int) -> FloatArray:
    """|X_k| for k = 0 .. last of the nfft-point DFT of ``v`` zero-padded to nfft, by
    Bluestein's chirp z-transform: with kn = (k^2 + n^2 - (k - n)^2) / 2,
    X_k = c_k sum_n (v_n c_n) conj(c_{k-n}), c_m = exp(-i pi m^2 / nfft), a convolution
    done with FFTs of the next power of two >= len(v) + last (for a 10 s run at 1 kHz and
    SPARC's defaults, 2^14 points instead of rfft's 2^18). Equal to
    ``abs(rfft(v, nfft))[:last + 1]`` to rounding (about 1e-12 of sum|v|); m^2 is reduced
    modulo 2 nfft in integers first, so the chirp's phase is exact."""
    n_v, n_k = v.size, last + 1
    m = np.arange(max(n_v, n_k), dtype=np.int64)
    chirp = np.exp(-1j * np.pi * ((m * m) % (2 * nfft)).astype(float) / nfft)
    size = 1 << math.ceil(math.log2(n_v + n_k - 1))
    a = np.zeros(size, dtype=complex)
    a[:n_v] = v * chirp[:n_v]
    b = np.zeros(size, dtype=complex)
    b[:n_k] = np.conj(chirp[:n_k])
    if n_v > 1:
        b[size - n_v + 1:] = np.conj(chirp[1:n_v][::-1])  # m = k - n < 0, wrapped
    x = np.fft.ifft(np.fft.fft(a) * np.fft.fft(b))[:n_k] * chirp[:n_k]
    return np.abs(x)


def _second_derivative(t: FloatArray, v: FloatArray, edge: int = 1) -> FloatArray:
    """d^2 v / dt^2 at every sample (n >= 3).

    Three-point differences (exact for a quadratic, on any grid) at the samples
    edge .. n-1-edge; the ``edge`` samples at each end are linearly extrapolated from the
    two nearest of those. edge = 1 uses every interior difference; edge = 2 also drops the
    differences that involve the end samples, for speeds obtained by one-sided
    differentiation (:func:`speed_profile`), whose O(dt^2) error would otherwise be divided
    by dt^2. edge is reduced when there are too few samples; n = 3 gives a constant.
    """
    h = np.diff(t)
    d2 = np.empty_like(v)
    d2[1:-1] = 2.0 * np.diff(np.diff(v) / h) / (h[1:] + h[:-1])
    if v.size == 3:
        d2[:] = d2[1]
        return d2
    edge = max(1, min(edge, (v.size - 2) // 2))
    lo, hi = edge, v.size - 1 - edge  # first and last trusted samples
    lo_slope = (d2[lo + 1] - d2[lo]) / (t[lo + 1] - t[lo])
    hi_slope = (d2[hi] - d2[hi - 1]) / (t[hi] - t[hi - 1])
    d2[:lo] = d2[lo] + lo_slope * (t[:lo] - t[lo])
    d2[hi + 1 :] = d2[hi] + hi_slope * (t[hi + 1 :] - t[hi])
    return d2


def log_dimensionless_jerk(
    t: ArrayLike, speed: ArrayLike | None = None, *, position: ArrayLike | None = None
) -> float | None:
    """Log dimensionless jerk (LDLJ), speed-based, dimensionless (larger is smoother).

    LDLJ = -ln( (t2 - t1)^3 / v_peak^2 * int_t1^t2 |d^2 v / dt^2|^2 dt )

    with v the speed, v_peak = max |v|, t1 = t[0], t2 = t[-1]: the speed-based form of
    Balasubramanian et al. (2015, J NeuroEng Rehabil 12:112; reference code
    siva82kb/SPARC ``log_dimensionless_jerk``), normalised by the peak speed (Hogan &
    Sternad 2009 also use the amplitude-normalised (t2 - t1)^5 / A^2 * int |jerk|^2, which
    is 720 for minimum jerk; not implemented). For a minimum-jerk movement this
    dimensionless jerk is exactly 720 * 64 / 225 = 204.8, LDLJ = -ln 204.8 = -5.3220,
    whatever its amplitude and duration. d^2|v|/dt^2 is the jerk magnitude |d^3x/dt^3| on
    a straight path; on a curved one they differ (the paper's Table 3 suggests the jerk
    magnitude for position data; this function stays speed-based, like the reference code).
    The integral is the trapezoidal rule over all of [t1, t2] with the second derivative
    from :func:`_second_derivative` (O(dt^2) accurate); the reference code sums interior
    second differences times dt and takes the duration as n * dt, so it differs by
    3 ln(n / (n - 1)) plus the two end half-cells (about 1e-4 at 100 Hz for its Gaussian
    example). Give the samples of one movement only (onset to end):
    rest before or after changes the value.

    Exactly one of ``speed`` (n,) m/s or ``position`` (n, D) m is given; from a position
    the speed is :func:`speed_profile`. None when there are fewer than 3 samples, the peak
    speed is 0, or the dimensionless jerk is <= MIN_DIMENSIONLESS_JERK (1e-9, i.e. LDLJ
    > 20.7): numerically zero jerk, as for constant speed, where LDLJ would be +inf.

    Args:
        t: (n,) s. speed: (n,) m/s. position: (n, D) m.
    """
    t = _times(t)
    if (speed is None) == (position is None):
        raise ValueError("give exactly one of speed or position")
    if position is not None:
        return _ldlj(t, speed_profile(t, position), edge=2)
    assert speed is not None  # exactly one of the two was given
    return _ldlj(t, _vector(speed, t.size), edge=1)


def _ldlj(t: FloatArray, v: FloatArray, edge: int) -> float | None:
    """LDLJ of speed v (n,) at times t (n,); edge as in :func:`_second_derivative`."""
    if t.size < 3:
        return None
    v_peak = float(np.max(np.abs(v)))
    if v_peak == 0.0:
        return None
    jerk_integral = _trapezoid(_second_derivative(t, v, edge) ** 2, t)
    dimensionless = (t[-1] - t[0]) ** 3 / v_peak**2 * jerk_integral
    if not dimensionless > MIN_DIMENSIONLESS_JERK:
        return None
    return -math.log(dimensionless)

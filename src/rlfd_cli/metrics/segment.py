"""Where a reach starts and ends (the movement segment every timing and smoothness measure
reads), robust to a tremor at the target. Conventions: the package docstring
(rlfd_cli.metrics).

The end of a reach is where the hand is **in the target and slow** (after Kinarm's visually
guided reaching, Coderre et al. 2009), not the last time its speed exceeds a threshold: a
patient's tremor at B keeps the speed hovering around 5 % of the peak for as long as the
recording lasts, which made a 10.7 s reach's movement time read 15.6 s (an assisted run on
a hairpin layout). "Slow" is judged on the speed of the position low-passed below the tremor band
(:func:`tremor_free_speed`): a tremor of a few mm at 4-12 Hz keeps the measured speed far
above 5 % of a slow reach's peak (2 mm at 5 Hz: 2 pi 5 Hz 2 mm = 63 mm/s, against 1.9 mm/s
for a 10 s reach of 0.2 m), and a tremor in line with the hand stops it for an instant
twice a period, which, while the hand is still coming in, would end the reach early (by up
to 0.25 s in the tests). At this task's pace (reaches of about 10 s, content well below
1 Hz) the low-passed speed is the measured one; on the sample sessions' runs and
demonstrations the end moved by -18 to +97 ms against the first instant the measured speed
dips below 5 % in the target, where the filter rounds off the last, sharpest part of the
stop, and on minimum-jerk reaches of 0.8-2 s it comes 29-8 ms after their 5 % point.
Faster reaches are lengthened more (a 0.5 s reach read 0.51 s against 0.44 s to its 5 %
point): the measure is made for this task's slow reaches. A record shorter than
MIN_FILTERED_S is judged on its measured speed.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from rlfd_cli.metrics.core import (
    MIN_MOVING_SPEED_M_PER_S,
    FloatArray,
    _moving_samples,
    _points,
    _times,
    _vector,
    speed_profile,
)

#: Movement onset and end: speed above / at or below this share of the peak speed.
ONSET_FRACTION = 0.05
#: Hz: the low-pass that takes a tremor off the speed judged at the end: the magnitude of a
#: 4th-order Butterworth run forwards and backwards, 1 / (1 + (f / fc)^8), applied with zero
#: phase in the frequency domain (-48 dB at 4 Hz, the low end of a pathological tremor's
#: 4-12 Hz and of the simulated patient's 4-6 Hz; -28 dB at 3 Hz; 0.996 at 1 Hz). A sharper
#: or higher cut-off (3 Hz of order 8, 2.5 Hz of order 6) ended the tests' reaches up to
#: 0.19 s early under a 3-4 Hz tremor for 20-30 ms less lag on the sample runs.
TREMOR_CUTOFF_HZ = 2.0
TREMOR_FILTER_ORDER = 4
#: s: each end of the record is extended by its mirror image this long before filtering
#: (the filter's response has died out well within it: a hand at rest stays at rest, and
#: the far ends meet only in the padding). A mirror, not the point reflection of filtfilt's
#: odd padding: reflected through the last sample, a tremor at B is continued about a
#: point up to one amplitude off its centre, a step that the filter turns into speed (a
#: 5 mm tremor at the end of a 10 s reach read up to 1.6 x the reach's peak speed in its
#: last 2 s; mirrored, 0.29 x, from the kink at the very end).
TREMOR_PAD_S = 1.0
#: s: a record shorter than this is not filtered (its measured speed is judged): mirrored
#: whole into its padding it is smoothed out of shape (a constant-speed record of 3-50
#: samples read a third of its speed). Four periods of the cut-off.
MIN_FILTERED_S = 2.0
#: m: the target radius when the caller knows none (the paper's goal tolerance, 10 mm).
GOAL_RADIUS_M = 0.01


class MovementBounds(NamedTuple):
    """Sample indices of the movement's onset and end (inclusive), and whether the end is
    the hand in the target and slow (False: it never was; the end is then the last sample
    whose tremor-free speed exceeds the threshold, or, when that speed never does, whose
    measured speed does)."""

    onset: int
    end: int
    in_target: bool


def tremor_free_speed(t: ArrayLike, position: ArrayLike) -> FloatArray:
    """Speed (n,) m/s of position (n, D) m at t (n,) s low-passed at TREMOR_CUTOFF_HZ.

    The positions are resampled linearly onto n uniform samples over [t[0], t[-1]] (skipped
    when t is uniform to 1e-6 of a period), each end extended by its mirror image
    (x[k:0:-1], TREMOR_PAD_S long or the whole record when shorter), the straight line from
    the first to the last padded sample taken off (so the ends meet in the FFT's
    wrap-around) and put back after the filter, which multiplies the spectrum by
    1 / (1 + (f / TREMOR_CUTOFF_HZ)^(2 TREMOR_FILTER_ORDER)) (numpy.fft, zero-padded to the
    next 2^a 3^b 5^c: 18000 for a 15.7 s run at 1 kHz, 0.8 ms against 2.3 ms at 32768);
    then differentiated as :func:`speed_profile` (central differences, one-sided of second
    order at the ends) and interpolated back at t. Fewer than 3 samples, a record shorter
    than MIN_FILTERED_S, or a rate at or below 2.5 x the cutoff: the measured speed.
    """
    t = _times(t)
    x = _points(position, t.size)
    n = t.size
    rate = (n - 1) / float(t[-1] - t[0]) if n > 1 else 0.0
    if n < 3 or rate <= 2.5 * TREMOR_CUTOFF_HZ or t[-1] - t[0] < MIN_FILTERED_S:
        return speed_profile(t, x)
    step = np.diff(t)
    uniform = float(np.max(np.abs(step * rate - 1.0))) <= 1e-6
    grid = t if uniform else np.linspace(t[0], t[-1], n)
    on_grid = x if uniform else np.column_stack([np.interp(grid, t, x[:, d])
                                                 for d in range(x.shape[1])])
    pad = min(n - 1, max(1, round(TREMOR_PAD_S * rate)))
    y = np.vstack([on_grid[pad:0:-1], on_grid, on_grid[-2:-pad - 2:-1]])
    line = np.linspace(0.0, 1.0, y.shape[0])[:, None] * (y[-1] - y[0]) + y[0]
    size = _fft_size(y.shape[0])
    gain = 1.0 / (1.0 + (np.fft.rfftfreq(size, 1.0 / rate) / TREMOR_CUTOFF_HZ)
                  ** (2 * TREMOR_FILTER_ORDER))
    smooth = np.fft.irfft(np.fft.rfft(y - line, n=size, axis=0) * gain[:, None], n=size,
                          axis=0)[pad:pad + n] + line[pad:pad + n]
    velocity = np.gradient(smooth, 1.0 / rate, axis=0, edge_order=2)
    speed = np.sqrt(np.einsum("ij,ij->i", velocity, velocity))
    return speed if uniform else np.interp(t, grid, speed)


def _fft_size(n: int) -> int:
    """The smallest 2^a 3^b 5^c >= n (n >= 1): a length pocketfft transforms fast."""
    best = 1 << (n - 1).bit_length()
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            k = p35
            while k < n:
                k *= 2
            best = min(best, k)
            p35 *= 3
        p5 *= 5
    return best


def movement_bounds(t: ArrayLike, position: ArrayLike, goal: ArrayLike,
                    goal_radius: float = GOAL_RADIUS_M, *, speed: FloatArray | None = None,
                    ) -> MovementBounds | None:
    """Onset and end of the reach to ``goal`` (None: the handle never moves).

    With v the measured speed (:func:`speed_profile`), v_f the tremor-free speed
    (:func:`tremor_free_speed`) and the hand's arrival the first sample within
    ``goal_radius`` of ``goal`` after it has been outside (the last sample when it never
    arrives), the threshold is ONSET_FRACTION (5 %) of the peak of v up to the arrival (the
    reach's own peak: a tremor at B, however fast, does not raise it):

    * onset: the first sample whose v exceeds the threshold;
    * end: the first sample from that peak on where the hand is within ``goal_radius`` of
      ``goal`` and slow: v_f at or below the threshold (in the target and slow; a tremor
      at B, which keeps v above the threshold or stops it for an instant, is neither);
    * when the hand is never in the target and slow (it stopped elsewhere), the end is the
      last sample whose v_f exceeds the threshold (``in_target`` False).

    The resolution is one sample period. Speeds <= MIN_MOVING_SPEED_M_PER_S never count.

    Args:
        t: (n,) s. position: (n, D) m. goal: (D,) m (the target, B). goal_radius: m (> 0).
        speed: (n,) m/s, :func:`speed_profile` of ``t`` and ``position`` when known.
    """
    t = _times(t)
    x = _points(position, t.size)
    goal = _vector(goal, x.shape[1], "goal")
    if not (goal_radius > 0.0 and math.isfinite(goal_radius)):
        raise ValueError(f"goal_radius must be finite and > 0, got {goal_radius}")
    v = speed_profile(t, x) if speed is None else _vector(speed, t.size)
    inside = np.sum((x - goal) ** 2, axis=1) <= goal_radius**2
    left = int(np.argmin(inside))  # the first sample outside (0 when none is inside)
    arrived = np.flatnonzero(inside[left:]) if not inside[left] else np.zeros(0, np.intp)
    arrival = left + int(arrived[0]) if arrived.size else t.size - 1
    peak = int(np.argmax(v[:arrival + 1]))
    threshold = max(ONSET_FRACTION * float(v[peak]), MIN_MOVING_SPEED_M_PER_S)
    moving = np.flatnonzero(v > threshold)
    if moving.size == 0:
        return None
    onset = int(moving[0])
    v_free = tremor_free_speed(t, x)
    ends = np.flatnonzero(inside[peak:] & (v_free[peak:] <= threshold))
    if ends.size:
        return MovementBounds(onset, max(peak + int(ends[0]), onset), True)
    still_moving = np.flatnonzero(v_free > threshold)
    end = int(still_moving[-1]) if still_moving.size else int(moving[-1])
    return MovementBounds(onset, max(end, onset), False)


def movement_time(
    t: ArrayLike, position: ArrayLike, speed_threshold: float = ONSET_FRACTION, *,
    relative: bool = True, speed: FloatArray | None = None, goal: ArrayLike | None = None,
    goal_radius: float = GOAL_RADIUS_M,
) -> float | None:
    """Movement time in s, t[end] - t[onset]; None when the handle never moves.

    With ``goal``: the reach's onset and end of :func:`movement_bounds` (the end: in the
    target and slow; ``speed_threshold`` and ``relative`` are not used), which is what
    :func:`rlfd_cli.metrics.trajectory_metrics` reports. Without it, speed only: from the
    first to the last sample whose speed exceeds ``speed_threshold * peak speed`` when
    ``relative`` (default 5 %), else ``speed_threshold`` m/s, so pauses in between count and
    a tremor at the end prolongs it; a run at constant non-zero speed has movement time ==
    duration. Resolution: one sample period. Speeds <= MIN_MOVING_SPEED_M_PER_S never count.

    Args:
        t: (n,) sample times in s. position: (n, D) positions in m. speed: (n,) m/s,
        :func:`speed_profile` of ``t`` and ``position`` when the caller has it already.
        goal: (D,) m, the target B. goal_radius: m, its radius.
    """
    t = _times(t)
    if speed is None:
        speed = speed_profile(t, position)
    if goal is not None:
        bounds = movement_bounds(t, position, goal, goal_radius, speed=speed)
        if bounds is None or bounds.end <= bounds.onset:  # no movement between them
            return None
        return float(t[bounds.end] - t[bounds.onset])
    moving = _moving_samples(speed, speed_threshold, relative)
    if moving.size == 0:
        return None
    return float(t[moving[-1]] - t[moving[0]])

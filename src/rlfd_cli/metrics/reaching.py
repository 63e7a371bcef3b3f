"""The standard reaching measures of one movement (after Kinarm's visually guided
reaching) and the minimal detectable change between two visits. Conventions: the
package docstring (rlfd_cli.metrics)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from rlfd_cli.metrics.core import (
    FloatArray,
    _points,
    _times,
    _vector,
    path_length,
    speed_profile,
)
from rlfd_cli.metrics.segment import (
    GOAL_RADIUS_M,
    ONSET_FRACTION,
    MovementBounds,
    movement_bounds,
)

__all__ = ["EXTREMUM_FRACTION", "ONSET_FRACTION", "ReachingMeasures",
           "minimal_detectable_change", "reaching_measures", "speed_extrema"]
#: A speed maximum (or minimum) counts when the speed falls (rises) by at least this share
#: of the peak speed on both sides of it: sensor-level wiggles are not sub-movements.
EXTREMUM_FRACTION = 0.10


class ReachingMeasures(NamedTuple):
    """Standard measures of one reach (after the Kinarm visually guided reaching task,
    Coderre et al. 2009): times in s, angle in rad, ratios dimensionless."""

    reaction_time_s: float
    initial_direction_error_rad: float | None
    initial_distance_ratio: float | None
    initial_speed_ratio: float
    speed_maxima: int


def speed_extrema(speed: ArrayLike, delta: float) -> tuple[list[int], list[int]]:
    """Indices of the maxima and minima of ``speed`` (n,) that stand out by ``delta`` (same
    unit as speed, > 0): a maximum is kept once the speed has risen at least ``delta``
    above the last minimum (or the first sample) before it and fallen ``delta`` below it
    after it; minima likewise, so maxima and minima alternate. Hysteresis peak picking:
    no filtering, every extremum at least ``delta`` deep."""
    v = _vector(speed)
    if not delta > 0.0:
        raise ValueError(f"delta must be > 0, got {delta}")
    maxima: list[int] = []
    minima: list[int] = []
    if v.size < 2:
        return maxima, minima
    # Only the turning points (and the ends) can be or end an extremum: walking them alone
    # gives the same extrema as walking every sample, in a loop hundreds of times shorter.
    d = np.diff(v)
    turning = np.flatnonzero(((d[:-1] > 0) & (d[1:] <= 0)) | ((d[:-1] < 0) & (d[1:] >= 0)))
    lo_i, hi_i = 0, 0
    rising = True  # looking for a maximum (after the start or a minimum)
    for i in [*(turning + 1).tolist(), v.size - 1]:
        if rising:
            if v[i] > v[hi_i]:
                hi_i = i
            if v[hi_i] - v[i] >= delta and v[hi_i] - v[lo_i] >= delta:
                maxima.append(hi_i)
                rising, lo_i = False, i
        else:
            if v[i] < v[lo_i]:
                lo_i = i
            if v[i] - v[lo_i] >= delta:
                minima.append(lo_i)
                rising, hi_i = True, i
    return maxima, minima


def reaching_measures(t: ArrayLike, position: ArrayLike, goal: ArrayLike,
                      goal_radius: float = GOAL_RADIUS_M, *,
                      speed: FloatArray | None = None) -> ReachingMeasures | None:
    """The reaching measures of one movement whose go cue is t[0] (None: it never moves).

    Onset and offset are those of the movement time,
    :func:`rlfd_cli.metrics.segment.movement_bounds` (onset: speed above ONSET_FRACTION,
    5 %, of the peak; offset: the hand in the target and slow, so a tremor at B adds no
    speed maxima); the initial phase runs from onset to the first speed minimum after the
    first speed maximum (:func:`speed_extrema` with EXTREMUM_FRACTION of the peak speed
    between onset and offset), or to offset when there is none.

    * reaction time: t[onset] - t[0] (s);
    * initial direction error: the angle (0..pi rad) between goal - x[onset] and
      x[end of initial phase] - x[onset]; None when either vector is zero;
    * initial distance ratio: path length of the initial phase / path length from onset
      to offset; None when that is zero;
    * initial speed ratio: peak speed in the initial phase / peak speed of the movement;
    * speed maxima: the number of speed maxima between onset and offset (1 for one
      bell-shaped reach; each corrective sub-movement adds one).

    Args:
        t: (n,) s. position: (n, D) m. goal: (D,) m (the target, B). goal_radius: m, its
        radius. speed: (n,) m/s, :func:`speed_profile` of ``t`` and ``position`` when the
        caller has it already.
    """
    t = _times(t)
    x = _points(position, t.size)
    goal = _vector(goal, x.shape[1], "goal")
    if speed is None:
        speed = speed_profile(t, x)
    return _measures(t, x, goal, speed, movement_bounds(t, x, goal, goal_radius, speed=speed))


def _measures(t: FloatArray, x: FloatArray, goal: FloatArray, speed: FloatArray,
              bounds: MovementBounds | None) -> ReachingMeasures | None:
    """:func:`reaching_measures` of checked inputs whose movement_bounds are known."""
    if bounds is None or bounds.end <= bounds.onset:
        return None
    onset, offset = bounds.onset, bounds.end
    segment = speed[onset:offset + 1]
    peak = float(np.max(segment))
    maxima, minima = speed_extrema(segment, EXTREMUM_FRACTION * peak)
    after_first = [m for m in minima if maxima and m > maxima[0]]
    end = onset + (after_first[0] if after_first else offset - onset)
    first_peak = float(np.max(speed[onset:end + 1]))
    aim, went = goal - x[onset], x[end] - x[onset]
    norms = float(np.linalg.norm(aim)) * float(np.linalg.norm(went))
    error = None
    if norms > 0.0:
        cosine = float(np.dot(aim, went)) / norms
        error = math.acos(min(1.0, max(-1.0, cosine)))
    total = path_length(x[onset:offset + 1])
    return ReachingMeasures(
        reaction_time_s=float(t[onset] - t[0]),
        initial_direction_error_rad=error,
        initial_distance_ratio=path_length(x[onset:end + 1]) / total if total > 0 else None,
        initial_speed_ratio=first_peak / peak,
        speed_maxima=max(1, len(maxima)))


def minimal_detectable_change(before: ArrayLike, after: ArrayLike
                              ) -> tuple[float, float] | None:
    """(change, MDC95) of a measure between two visits, each the mean of its runs.

    change = mean(after) - mean(before). The measurement error is estimated from the
    within-session variability: s^2 pooled over both visits ((n_a-1) s_a^2 + (n_b-1) s_b^2)
    / (n_a + n_b - 2); a visit's mean has SEM_a = s / sqrt(n_a), and MDC95 =
    1.96 sqrt(SEM_a^2 + SEM_b^2), which is the usual 1.96 sqrt(2) SEM for visits of equal
    size. A change counts as real only when |change| > MDC95. None when a visit has fewer
    than two values (no within-session variability to estimate it from).

    Args:
        before, after: (n_a,), (n_b,) the measure of each run of the earlier / later visit.
    """
    a, b = _vector(before, name="before"), _vector(after, name="after")
    if a.size < 2 or b.size < 2:
        return None
    pooled = (((a.size - 1) * np.var(a, ddof=1) + (b.size - 1) * np.var(b, ddof=1))
              / (a.size + b.size - 2))
    mdc = 1.96 * math.sqrt(pooled / a.size + pooled / b.size)
    return float(np.mean(b) - np.mean(a)), mdc

"""Movement metrics of one run: timing, path, deviation from the learnt mean, force,
smoothness (SPARC, LDLJ) and assistance level. Pure numpy: no I/O, no plotting.

Conventions, for every function:

* ``t`` (n,) s, strictly increasing (not necessarily uniform); ``position`` (n, 2) m
  (any (n, D) works); ``force`` (n, 2) N; ``speed`` (n,) m/s; stiffness (m,) N/m.
* Velocity is ``np.gradient(position, t, axis=0)``: second-order central differences inside
  (exact for motion at constant speed, also on a non-uniform grid) and second-order one-sided
  differences at the two ends (first-order when there are only two samples); the speed is
  its Euclidean norm. This module does not filter: smoothness metrics of raw, noisy data
  measure the noise, so low-pass filter the data first (Balasubramanian et al. 2015).
* A metric that does not exist for the input (no movement, start == goal, no force recorded)
  is ``None``, never NaN or inf. Malformed input (wrong shapes, NaN, t not increasing)
  raises ``ValueError``.

Keys of :func:`trajectory_metrics` (flat dict of plain ``float`` or ``None``; the count
``speed_maxima`` is an ``int``):

``duration_s``
    t[-1] - t[0] (s), the whole recording.
``movement_time_s``
    :func:`movement_time` with the goal (:func:`movement_bounds`), in s: from movement
    onset (the first sample whose speed exceeds 5% of the reach's peak speed, the peak
    before the hand reached B) to its end, the first sample from that peak on where the
    hand is within the goal radius of B and slow, its speed low-passed below the tremor
    band (:func:`tremor_free_speed`, 2 Hz) at or below that 5%; so a tremor at B neither
    prolongs it nor ends it early. When the hand never is in the target and slow, the end
    is the last sample whose low-passed speed exceeds the threshold. None when the handle
    never moves. (It used to end at the last sample above the threshold, which a tremor at
    B kept going: same key, corrected definition.)
``path_length_m``
    :func:`path_length`: length of the sampled polyline (m).
``path_length_ratio``
    :func:`path_length_ratio`: path length / |goal - start| (1 for a straight path; >= 1 for
    a path from start to goal); None when start == goal.
``rms_path_deviation_m``, ``max_path_deviation_m``
    :func:`path_deviation`: RMS and maximum distance (m) from each sample to the nearest
    point of the mean path mu (the curve in space, whatever the timing): how far the hand
    strayed from the path; None without ``mu`` or off the plane.
``rms_deviation_m``, ``max_deviation_m``
    :func:`deviation_from_mean`: RMS and maximum Euclidean distance (m) between each sample
    and the GMR mean mu at the same clock time, a timing measure (a run on the path at
    another pace reads far from mu(t)); None without ``grid_t``/``mu``.
``share_within_3sigma``
    :func:`share_within_band` with n_std = 3: share (0..1) of samples whose Mahalanobis
    distance to mu(t) under Sigma(t) is <= 3; None without ``sigma``.
``share_within_3sigma_of_path``
    :func:`share_within_tube` with n_std = 3: share (0..1) of samples within 3 sigma_n of the
    mean path across it, whatever their timing (the band Fig. 8a draws); None without
    ``sigma`` or off the plane.
``peak_force_n``, ``mean_force_n``
    :func:`force_stats`: maximum and sample mean of |F| (N); None without force.
``peak_speed_m_per_s``
    :func:`peak_speed`: maximum speed (m/s).
``sparc``
    :func:`sparc` (dimensionless, <= 0; closer to 0 is smoother) of the speed profile over
    the movement (onset to end of ``movement_time_s``), resampled to a uniform grid;
    None when the handle never moves or the movement is too short to have a spectrum.
``ldlj``
    :func:`log_dimensionless_jerk` (dimensionless, speed-based; larger, i.e. less negative,
    is smoother; -5.32 for minimum jerk) of the same movement segment; None when it does
    not exist (fewer than 3 samples, no movement, zero jerk).
``mean_k_t_n_per_m``, ``mean_k_n_n_per_m``
    :func:`mean_stiffness`: sample mean of the applied tangential / normal stiffness (N/m),
    the assistance level; None when not given.
``reaction_time_s``, ``initial_direction_error_rad``, ``initial_distance_ratio``, \
``initial_speed_ratio``, ``speed_maxima``
    :func:`reaching_measures`: the Kinarm visually guided reaching measures that the
    keys above do not already give (movement time, path-length ratio, peak speed); None
    when the handle never moves.

Success, collision and safety-event metrics live with the geometry and controller code.
"""


from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rlfd_cli.metrics.core import (
    MIN_DIMENSIONLESS_JERK,
    MIN_MOVING_SPEED_M_PER_S,
    MIN_STRAIGHT_DISTANCE_M,
    PATH_CHORD_M,
    PATH_SAMPLES,
    SIGMA_ABS_FLOOR_M2,
    SIGMA_REL_FLOOR,
    Deviation,
    FloatArray,
    ForceStats,
    MeanStiffness,
    _points,
    _times,
    _vector,
    deviation_from_mean,
    duration,
    force_stats,
    interpolate_covariance,
    interpolate_mean,
    mahalanobis_distance,
    mean_stiffness,
    path_deviation,
    path_length,
    path_length_ratio,
    peak_speed,
    share_within_band,
    share_within_tube,
    speed_profile,
    tube_distance,
)
from rlfd_cli.metrics.reaching import (
    EXTREMUM_FRACTION,
    ReachingMeasures,
    _measures,
    minimal_detectable_change,
    reaching_measures,
    speed_extrema,
)
from rlfd_cli.metrics.segment import (
    GOAL_RADIUS_M,
    ONSET_FRACTION,
    TREMOR_CUTOFF_HZ,
    MovementBounds,
    movement_bounds,
    movement_time,
    tremor_free_speed,
)
from rlfd_cli.metrics.smoothness import _ldlj, log_dimensionless_jerk, sparc

__all__ = [
    "EXTREMUM_FRACTION", "GOAL_RADIUS_M", "MIN_DIMENSIONLESS_JERK",
    "MIN_MOVING_SPEED_M_PER_S", "MIN_STRAIGHT_DISTANCE_M", "ONSET_FRACTION", "PATH_CHORD_M",
    "PATH_SAMPLES", "SIGMA_ABS_FLOOR_M2", "SIGMA_REL_FLOOR", "TREMOR_CUTOFF_HZ",
    "Deviation", "ForceStats", "MeanStiffness", "MovementBounds", "ReachingMeasures",
    "deviation_from_mean", "duration", "force_stats", "interpolate_covariance",
    "interpolate_mean", "log_dimensionless_jerk", "mahalanobis_distance", "mean_stiffness",
    "minimal_detectable_change", "movement_bounds", "movement_time", "path_deviation",
    "path_length", "path_length_ratio", "peak_speed", "reaching_measures",
    "share_within_band", "share_within_tube", "sparc", "speed_extrema", "speed_profile",
    "trajectory_metrics", "tremor_free_speed", "tube_distance",
]


def _uniform(t: FloatArray, v: FloatArray) -> tuple[FloatArray, float]:
    """v (n,) resampled linearly onto n uniform samples over [t[0], t[-1]], and the rate in
    Hz (a no-op up to rounding when t is already uniform). n >= 2."""
    grid = np.linspace(t[0], t[-1], t.size)
    return np.interp(grid, t, v), (t.size - 1) / float(t[-1] - t[0])


def _smoothness(t: FloatArray, speed: FloatArray, bounds: MovementBounds | None
                ) -> tuple[float | None, float | None]:
    """(SPARC, LDLJ) of the movement segment: samples from onset to end (movement_bounds)."""
    if bounds is None or bounds.end <= bounds.onset:
        return None, None
    part = slice(bounds.onset, bounds.end + 1)
    seg_t, seg_v = t[part], speed[part]
    uniform_v, fs = _uniform(seg_t, seg_v)
    # A segment reaching the first or last sample starts on a one-sided speed difference.
    edge = 2 if bounds.onset == 0 or bounds.end == t.size - 1 else 1
    return sparc(uniform_v, fs), _ldlj(seg_t, seg_v, edge)


def trajectory_metrics(
    t: ArrayLike,
    position: ArrayLike,
    force: ArrayLike | None = None,
    *,
    start: ArrayLike,
    goal: ArrayLike,
    grid_t: ArrayLike | None = None,
    mu: ArrayLike | None = None,
    sigma: ArrayLike | None = None,
    k_t: ArrayLike | None = None,
    k_n: ArrayLike | None = None,
    goal_radius: float = GOAL_RADIUS_M,
) -> dict[str, float | int | None]:
    """All metrics of one run as a flat dict of float / None (keys: module docstring).

    SPARC and LDLJ use the speed over the movement segment (onset to end of
    ``movement_time_s``, :func:`movement_bounds`); SPARC resamples it to a uniform grid of
    the same number of samples. Deviation metrics need grid_t and mu, the band share also
    sigma.

    Args:
        t: (n,) s. position: (n, D) m. force: (n', D) N or None. start, goal: (D,) m.
        grid_t: (m,) s. mu: (m, D) m. sigma: (m, D, D) m^2. k_t, k_n: (m',) N/m or None.
        goal_radius: m, the target radius around ``goal`` (the task's goal tolerance).
    """
    t = _times(t)
    x = _points(position, t.size)
    if (mu is not None or sigma is not None) and (grid_t is None or mu is None):
        raise ValueError("mu needs grid_t, and sigma needs grid_t and mu")
    goal = _vector(goal, x.shape[1], "goal")
    speed = speed_profile(t, x)
    bounds = movement_bounds(t, x, goal, goal_radius, speed=speed)
    sparc_value, ldlj_value = _smoothness(t, speed, bounds)
    deviation = share = tube = on_path = None
    if mu is not None and grid_t is not None:  # (checked above: mu and sigma need grid_t)
        deviation = deviation_from_mean(t, x, grid_t, mu)
        if x.shape[1] == 2:
            on_path = path_deviation(x, mu)
        if sigma is not None:
            share = share_within_band(t, x, grid_t, mu, sigma, 3.0)
            if x.shape[1] == 2:
                tube = share_within_tube(x, mu, sigma, 3.0)
    forces = force_stats(force)
    stiffness = mean_stiffness(k_t, k_n)
    reach = _measures(t, x, goal, speed, bounds)  # the speed and bounds computed once, above
    return {
        "duration_s": duration(t),
        "movement_time_s": (None if bounds is None or bounds.end <= bounds.onset
                            else float(t[bounds.end] - t[bounds.onset])),
        "path_length_m": path_length(x),
        "path_length_ratio": path_length_ratio(x, start, goal),
        "rms_path_deviation_m": None if on_path is None else on_path.rms_m,
        "max_path_deviation_m": None if on_path is None else on_path.max_m,
        "rms_deviation_m": None if deviation is None else deviation.rms_m,
        "max_deviation_m": None if deviation is None else deviation.max_m,
        "share_within_3sigma": share,
        "share_within_3sigma_of_path": tube,
        "peak_force_n": forces.peak_n,
        "mean_force_n": forces.mean_n,
        "peak_speed_m_per_s": float(np.max(speed)),
        "sparc": sparc_value,
        "ldlj": ldlj_value,
        "mean_k_t_n_per_m": stiffness.k_t_n_per_m,
        "mean_k_n_n_per_m": stiffness.k_n_n_per_m,
        **(dict.fromkeys(ReachingMeasures._fields) if reach is None else reach._asdict()),
    }

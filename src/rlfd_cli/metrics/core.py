"""Metrics core: input validation, timing and path, deviation from the learnt mean
(GMR mu, Sigma), force and the assistance level. Conventions: the package docstring
(rlfd_cli.metrics)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rlfd_cli.polyline import nearest_vertex, path_distance

FloatArray = NDArray[np.float64]

# |goal - start| at or below this (m) means start == goal: no straight-line reference.
MIN_STRAIGHT_DISTANCE_M = 1e-9
# Covariance eigenvalues are floored at REL * (largest eigenvalue of the same Sigma(t)), and
# at ABS m^2 when Sigma(t) is zero, before inverting (see share_within_band).
SIGMA_REL_FLOOR = 1e-12
SIGMA_ABS_FLOOR_M2 = 1e-30
# Speeds at or below this (m/s) never count as movement: differentiating a position held
# constant gives round-off speeds of ~1e-13 m/s at 1 kHz, which a threshold relative to the
# peak speed would otherwise call a movement. (Far below sensor noise: not a noise filter.)
MIN_MOVING_SPEED_M_PER_S = 1e-6
# A dimensionless jerk at or below this is numerically zero (constant or linear speed, where
# LDLJ = +inf in exact arithmetic; round-off leaves ~1e-20). Real movements have DJ >> 1.
MIN_DIMENSIONLESS_JERK = 1e-9


class Deviation(NamedTuple):
    """RMS and maximum Euclidean distance (m) from the mean: at the same moment
    (:func:`deviation_from_mean`) or from the nearest point of the path
    (:func:`path_deviation`)."""

    rms_m: float
    max_m: float


class ForceStats(NamedTuple):
    """Peak and mean of the force magnitude |F| in N (None when no force was recorded)."""

    peak_n: float | None
    mean_n: float | None


class MeanStiffness(NamedTuple):
    """Mean applied tangential and normal stiffness in N/m (None when not given)."""

    k_t_n_per_m: float | None
    k_n_n_per_m: float | None


# --------------------------------------------------------------------------- validation


def _times(t: ArrayLike) -> FloatArray:
    """t as a finite, strictly increasing (n,) float array, n >= 1."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"t must have shape (n,) with n >= 1, got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("t must be finite")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("t must be strictly increasing")
    return t


def _points(x: ArrayLike, n: int | None = None, name: str = "position") -> FloatArray:
    """x as a finite (n, D) float array (n checked when given)."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or (n is not None and x.shape[0] != n):
        want = "(n, D)" if n is None else f"({n}, D)"
        raise ValueError(f"{name} must have shape {want}, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be finite")
    return x


def _vector(x: ArrayLike, n: int | None = None, name: str = "speed") -> FloatArray:
    """x as a finite (n,) float array (n checked when given)."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or (n is not None and x.size != n):
        want = "(n,)" if n is None else f"({n},)"
        raise ValueError(f"{name} must have shape {want}, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be finite")
    return x


def _trapezoid(y: FloatArray, t: FloatArray) -> float:
    """Trapezoidal integral of y(t) (numpy 1.26 has no np.trapezoid)."""
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


# --------------------------------------------------------------------------- time and path


def duration(t: ArrayLike) -> float:
    """Length of the recording t[-1] - t[0] in s (0 for one sample). t: (n,) s."""
    t = _times(t)
    return float(t[-1] - t[0])


def speed_profile(t: ArrayLike, position: ArrayLike) -> FloatArray:
    """Speed |dx/dt| (n,) in m/s of position (n, D) m sampled at t (n,) s.

    np.gradient with the sample times: central differences inside, second-order one-sided
    differences at the ends (first-order for n = 2); zeros for a single sample.
    """
    t = _times(t)
    x = _points(position, t.size)
    if t.size < 2:
        return np.zeros(t.size)
    v = np.gradient(x, t, axis=0, edge_order=2 if t.size >= 3 else 1)
    return np.linalg.norm(v, axis=1)


def peak_speed(t: ArrayLike, position: ArrayLike) -> float:
    """Maximum of :func:`speed_profile` in m/s. t: (n,) s; position: (n, D) m."""
    return float(np.max(speed_profile(t, position)))


def _moving_samples(speed: FloatArray, speed_threshold: float,
                    relative: bool) -> NDArray[np.intp]:
    """Indices of samples whose speed exceeds the threshold and MIN_MOVING_SPEED_M_PER_S
    (empty when none does)."""
    if speed_threshold < 0.0 or not math.isfinite(speed_threshold):
        raise ValueError(f"speed_threshold must be finite and >= 0, got {speed_threshold}")
    threshold = speed_threshold * float(np.max(speed)) if relative else speed_threshold
    return np.flatnonzero(speed > max(threshold, MIN_MOVING_SPEED_M_PER_S))


def path_length(position: ArrayLike) -> float:
    """Length in m of the polyline through position (n, D) m (0 for n <= 1)."""
    x = _points(position)
    return float(np.sum(np.linalg.norm(np.diff(x, axis=0), axis=1)))


def path_length_ratio(position: ArrayLike, start: ArrayLike, goal: ArrayLike) -> float | None:
    """Path length / straight-line distance |goal - start| (dimensionless).

    1 for a straight path from start to goal, >= 1 for any path that starts at ``start``
    and ends at ``goal``. None when |goal - start| <= MIN_STRAIGHT_DISTANCE_M (1e-9 m):
    for start == goal there is no straight-line reference.

    Args:
        position: (n, D) m. start, goal: (D,) m.
    """
    x = _points(position)
    start = _vector(start, x.shape[1], "start")
    goal = _vector(goal, x.shape[1], "goal")
    straight = float(np.linalg.norm(goal - start))
    if straight <= MIN_STRAIGHT_DISTANCE_M:
        return None
    return path_length(x) / straight


# --------------------------------------------------------------------------- learnt model


def interpolate_mean(t: ArrayLike, grid_t: ArrayLike, mu: ArrayLike) -> FloatArray:
    """GMR mean mu (m, D) m on grid_t (m,) s, linearly interpolated at t (n,) s -> (n, D) m.

    Sample times before grid_t[0] or after grid_t[-1] take the end values (np.interp).
    """
    t = _times(t)
    grid_t = _times(grid_t)
    mu = _points(mu, grid_t.size, "mu")
    return np.stack([np.interp(t, grid_t, mu[:, d]) for d in range(mu.shape[1])], axis=1)


def interpolate_covariance(t: ArrayLike, grid_t: ArrayLike, sigma: ArrayLike) -> FloatArray:
    """GMR covariance sigma (m, D, D) m^2 interpolated at t (n,) s -> (n, D, D) m^2.

    Each entry is interpolated linearly on its own (a convex combination of two covariances,
    so still symmetric positive semi-definite); outside grid_t the end values are used.
    """
    t = _times(t)
    grid_t = _times(grid_t)
    sigma = np.asarray(sigma, dtype=float)
    if sigma.ndim != 3 or sigma.shape[0] != grid_t.size or sigma.shape[1] != sigma.shape[2]:
        raise ValueError(f"sigma must have shape ({grid_t.size}, D, D), got {sigma.shape}")
    if not np.all(np.isfinite(sigma)):
        raise ValueError("sigma must be finite")
    flat = sigma.reshape(grid_t.size, -1)
    out = np.stack([np.interp(t, grid_t, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape(t.size, sigma.shape[1], sigma.shape[2])


def deviation_from_mean(
    t: ArrayLike, position: ArrayLike, grid_t: ArrayLike, mu: ArrayLike
) -> Deviation:
    """RMS and max Euclidean distance (m) between position(t) and the GMR mean mu(t).

    mu is interpolated at the sample times (:func:`interpolate_mean`; end values outside
    the grid). The RMS is over samples, sqrt(mean_i |x_i - mu(t_i)|^2), which is the time
    average for uniform sampling.

    Args:
        t: (n,) s. position: (n, D) m. grid_t: (m,) s. mu: (m, D) m.
    """
    t = _times(t)
    x = _points(position, t.size)
    ref = interpolate_mean(t, grid_t, mu)
    if ref.shape[1] != x.shape[1]:
        raise ValueError(f"mu has {ref.shape[1]} columns, position {x.shape[1]}")
    distance = np.linalg.norm(x - ref, axis=1)
    return Deviation(float(np.sqrt(np.mean(distance**2))), float(np.max(distance)))


#: m: :func:`path_deviation` takes a vertex of the mean path every so many of its ticks that
#: no chord is longer than this (sagitta c^2 / 8R: 0.05 mm on a 10 mm radius turn), and
#: measures every PATH_SAMPLES-th sample of the run (10 ms at 1 kHz: on a hairpin layout's
#: assisted run the RMS moved by 0.5 um and the max by 3 um against every sample on every tick of
#: mu, in 3 ms a run against 46 ms).
PATH_CHORD_M = 0.002
PATH_SAMPLES = 10


def path_deviation(position: ArrayLike, mu: ArrayLike) -> Deviation:
    """RMS and max distance (m) from each sample to the mean path mu as a curve in space,
    whatever the timing: sqrt(mean_i d_i^2) and max_i d_i with d_i the distance from x_i to
    the nearest point of the polyline mu (:func:`rlfd_cli.polyline.path_distance`, the
    check's distance to the mean path: the exact distance to the segments at the nearest
    vertex), through every k-th tick of mu with k the largest that keeps every chord within
    PATH_CHORD_M (2 mm; k = 1 for a coarse mu), over every PATH_SAMPLES-th sample (10) of
    the run from the first. A run on the path at any pace reads ~0 here, however far it is
    from mu at the same moment (:func:`deviation_from_mean`).

    Args:
        position: (n, 2) m, n >= 1. mu: (m, 2) m, the GMR mean at its ticks, m >= 1.
    """
    x = _points(position)
    path = _points(mu, name="mu")
    if x.shape[1] != 2 or path.shape[1] != 2:
        raise ValueError(f"path_deviation is planar: position {x.shape}, mu {path.shape}")
    if x.shape[0] == 0 or path.shape[0] == 0:
        raise ValueError("position and mu need at least one sample each")
    step = np.hypot(*np.diff(path, axis=0).T)
    longest = float(np.max(step)) if step.size else 0.0
    every = max(1, int(PATH_CHORD_M // longest)) if longest > 0 else max(1, path.shape[0])
    distance = path_distance(x[::PATH_SAMPLES, 0], x[::PATH_SAMPLES, 1], path, every=every)
    return Deviation(float(np.sqrt(np.mean(distance**2))), float(np.max(distance)))


def mahalanobis_distance(deviation: ArrayLike, sigma: ArrayLike) -> FloatArray:
    """sqrt(d^T Sigma^-1 d) (n,) for deviations d (n, D) m and covariances Sigma (n, D, D) m^2.

    Numerically safe for singular or slightly indefinite Sigma: Sigma is symmetrised, and
    its eigenvalues are floored at SIGMA_REL_FLOOR (1e-12) times its largest eigenvalue and
    at SIGMA_ABS_FLOOR_M2 (1e-30 m^2) before inverting. A deviation along a direction of
    (near-)zero variance therefore counts as very far, and d = 0 is always at distance 0.
    """
    d = np.asarray(deviation, dtype=float)
    s = np.asarray(sigma, dtype=float)
    if s.shape != d.shape + d.shape[-1:]:
        raise ValueError(f"sigma shape {s.shape} does not match deviations {d.shape}")
    s = 0.5 * (s + np.swapaxes(s, -1, -2))
    if d.shape[-1] == 2:
        return _mahalanobis_2d(d, s)
    eigval, eigvec = np.linalg.eigh(s)  # ascending eigenvalues, orthonormal eigenvectors
    floor = np.maximum(SIGMA_REL_FLOOR * eigval[..., -1:], SIGMA_ABS_FLOOR_M2)
    eigval = np.maximum(eigval, floor)
    along = np.einsum("...ij,...i->...j", eigvec, d)  # components on the eigenvectors
    return np.sqrt(np.sum(along**2 / eigval, axis=-1))


def _mahalanobis_2d(d: FloatArray, s: FloatArray) -> FloatArray:
    """:func:`mahalanobis_distance` for D = 2 in closed form (the planar case: a batched
    LAPACK eigh of 10^4 2x2 matrices per run was a tenth of a report's time). Symmetric
    [[a, b], [b, c]] has eigenvalues (a + c)/2 +- hypot((a - c)/2, b) and, for the larger,
    the eigenvector (cos th, sin th) with th = atan2(2b, a - c) / 2; same floors."""
    a, b, c = s[..., 0, 0], s[..., 0, 1], s[..., 1, 1]
    half_sum, radius = 0.5 * (a + c), np.hypot(0.5 * (a - c), b)
    big, small = half_sum + radius, half_sum - radius
    floor = np.maximum(SIGMA_REL_FLOOR * big, SIGMA_ABS_FLOOR_M2)
    big, small = np.maximum(big, floor), np.maximum(small, floor)
    theta = 0.5 * np.arctan2(2.0 * b, a - c)
    cos, sin = np.cos(theta), np.sin(theta)
    along_big = d[..., 0] * cos + d[..., 1] * sin
    along_small = d[..., 1] * cos - d[..., 0] * sin
    return np.sqrt(along_big**2 / big + along_small**2 / small)


def share_within_band(
    t: ArrayLike,
    position: ArrayLike,
    grid_t: ArrayLike,
    mu: ArrayLike,
    sigma: ArrayLike,
    n_std: float = 3.0,
) -> float:
    """Share (0..1) of samples within n_std standard deviations of the GMR mean.

    A sample is within the band when its Mahalanobis distance sqrt(d^T Sigma(t)^-1 d) <=
    n_std, with d = x(t) - mu(t) and mu, Sigma interpolated at t
    (:func:`interpolate_mean`, :func:`interpolate_covariance`); see
    :func:`mahalanobis_distance` for the treatment of near-singular Sigma.

    Args:
        t: (n,) s. position: (n, D) m. grid_t: (m,) s. mu: (m, D) m. sigma: (m, D, D) m^2.
        n_std: band half-width in standard deviations (> 0).
    """
    if not n_std > 0.0:
        raise ValueError(f"n_std must be > 0, got {n_std}")
    t = _times(t)
    x = _points(position, t.size)
    ref = interpolate_mean(t, grid_t, mu)
    cov = interpolate_covariance(t, grid_t, sigma)
    if ref.shape[1] != x.shape[1] or cov.shape[1] != x.shape[1]:
        raise ValueError("mu and sigma must have as many dimensions as position")
    distance = mahalanobis_distance(x - ref, cov)
    return float(np.mean(distance <= n_std))


#: :func:`share_within_tube` reads every TUBE_SAMPLES-th sample of a run (20 ms at 1 kHz: a
#: share, not a peak); :func:`tube_distance` bounds the path's ticks TUBE_CHUNK at a time in
#: the nearest-tick search (about sqrt of a 10 s path's 10^4 ticks: 3.4 ms a run against
#: 22.7 ms in chunks of 16, measured on the demo's run; the same ticks either way).
TUBE_SAMPLES = 20
TUBE_CHUNK = 100
#: A mean path moving less than this over two ticks (m) stands still there (no heading).
TUBE_STILL_M = 1e-9


def tube_distance(position: ArrayLike, mu: ArrayLike, sigma: ArrayLike) -> FloatArray:
    """Distance (n,) of each sample from the mean path across it, in the band's standard
    deviations, whatever its timing (the band Fig. 8a draws): the offset from the nearest
    tick of the path mu (m, 2) m along the path's normal there, over sigma_n = sqrt(v^T
    Sigma v) (v the unit normal, Sigma (m, 2, 2) m^2); where the path stands still, the
    Mahalanobis distance under Sigma there; a non-finite sample is outside (inf).
    position (n, 2) m."""
    x = np.asarray(position, dtype=float)
    mu = np.asarray(mu, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    finite = np.isfinite(x).all(axis=1)
    if not finite.all():  # the nearest-tick search takes finite points only
        out = np.full(len(x), np.inf)
        out[finite] = tube_distance(x[finite], mu, sigma)
        return out
    j = nearest_vertex(x, mu, TUBE_CHUNK) if len(x) else np.zeros(0, np.intp)
    d = x - mu[j]
    heading = mu[np.minimum(j + 1, len(mu) - 1)] - mu[np.maximum(j - 1, 0)]  # across j
    length = np.hypot(heading[:, 0], heading[:, 1])
    moving = length > TUBE_STILL_M
    v = np.column_stack([-heading[:, 1], heading[:, 0]]) / np.where(moving, length, 1.0)[:, None]
    var_n = np.einsum("ni,nij,nj->n", v, sigma[j], v)
    across = np.abs((d * v).sum(-1)) / np.sqrt(np.maximum(var_n, SIGMA_ABS_FLOOR_M2))
    return np.where(moving, across, mahalanobis_distance(d, sigma[j]))


def share_within_tube(position: ArrayLike, mu: ArrayLike, sigma: ArrayLike,
                      n_std: float = 3.0) -> float:
    """Share (0..1) of a run's samples (every TUBE_SAMPLES-th) within n_std of the mean path
    across it (:func:`tube_distance`). position (n, 2) m; mu (m, 2) m; sigma (m, 2, 2) m^2."""
    if not n_std > 0.0:
        raise ValueError(f"n_std must be > 0, got {n_std}")
    x = np.asarray(position, dtype=float)[::TUBE_SAMPLES]
    return float(np.mean(tube_distance(x, mu, sigma) <= n_std)) if len(x) else 0.0


# --------------------------------------------------------------------------- force, stiffness


def force_stats(force: ArrayLike | None) -> ForceStats:
    """Peak and sample mean of |F| in N for force (n, D) N; (None, None) when force is None
    or has no samples (no force recorded)."""
    if force is None:
        return ForceStats(None, None)
    f = np.asarray(force, dtype=float)
    if f.ndim != 2:
        raise ValueError(f"force must have shape (n, D), got {f.shape}")
    if f.shape[0] == 0:
        return ForceStats(None, None)
    magnitude = np.linalg.norm(_points(f, name="force"), axis=1)
    return ForceStats(float(np.max(magnitude)), float(np.mean(magnitude)))


def _mean_or_none(k: ArrayLike | None, name: str) -> float | None:
    if k is None:
        return None
    k = _vector(np.atleast_1d(np.asarray(k, dtype=float)), name=name)
    return float(np.mean(k)) if k.size else None


def mean_stiffness(k_t: ArrayLike | None, k_n: ArrayLike | None) -> MeanStiffness:
    """Sample means (N/m) of the applied tangential and normal stiffness over a run, the
    assistance level. k_t, k_n: (m,) N/m (the controller's ticks), or None -> None."""
    return MeanStiffness(_mean_or_none(k_t, "k_t"), _mean_or_none(k_n, "k_n"))

"""Assist-as-needed across sessions: the next session's stiffness from this session's runs.

The learnt schedule k_L(t) (eq. 8, capped at k_max) is the most assistance the robot ever
gives. Adaptation multiplies it by a scale s_j in [0, 1] per stretch j of the movement (time
windows of ``window_s`` s; s(t) is interpolated linearly between window centres, so the
stiffness has no steps), and never goes below the profile's floor:

    k(t) = min(k_L(t), max(k_floor, s(t) k_L(t)))            (never above k_L, so <= k_max)

Per session n and stretch j, per axis (T and N), the Emken et al. (2007) assist-as-needed law
with a dead-band and a success-rate term:

    s_{n+1,j} = f s_{n,j} + g max(0, z_{n,j} - z_db) + h (p* - p_n)

* z_{n,j}: the ``quantile`` (95%) over the session's assisted runs and the window's ticks of
  |error| / (3 sigma): the patient's deviation from the mean path in units of the therapist's
  demonstrated band (3 sigma, eqs 9-10). Inside the dead-band z_db the error counts as zero
  (Emken's weighting: variability the therapist showed is not an error).
* f < 1: forgetting: assistance that is not needed decays by (1 - f) per session.
* p_n: the share of assisted runs that succeeded; p* the target success rate; h its gain.
* The change per session is limited (``max_decrease``, ``max_increase``, in units of k_L), and
  s_j is kept in [s_low_j, 1] with s_low_j = min(1, k_floor / max k_L over the window) (below
  that the floor holds every tick of the window, so lowering s further would only delay a rise).
* A stretch no run reached (a protective stop before it) keeps its scale.

Everything here is pure numpy; shapes are given in each docstring. Units: s, m, N/m.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.model.schedule import rotation

FloatArray = NDArray[np.float64]

#: Stiffness floor (N/m) when the profile sets none: a 5 N push then moves the handle 5 cm
#: off the mean path, so the robot still shows the way but no longer carries the arm.
DEFAULT_K_FLOOR = 100.0


@dataclass(frozen=True)
class AdaptationLaw:
    """Parameters of the law (module docstring). Scales are fractions of the learnt k."""

    window_s: float = 0.5  # s: length of one stretch
    forgetting: float = 0.85  # f: unused assistance decays by 15% of its level per session
    error_gain: float = 0.5  # g: scale added per band-width of error beyond the dead-band
    dead_band: float = 1.0  # z_db: errors within the demonstrated 3-sigma band are free
    target_success: float = 0.75  # p*: between Metzger et al. 2014 (~70%) and the 85% rule
    success_gain: float = 0.5  # h: scale added per unit of success below the target
    max_decrease: float = 0.15  # largest fall of a scale in one session
    max_increase: float = 0.5  # largest rise in one session (raising is the safe direction)
    quantile: float = 0.95  # which error quantile of a window counts

    def __post_init__(self) -> None:
        checks = {
            "window_s": 0.0 < self.window_s <= 60.0,
            "forgetting": 0.0 < self.forgetting <= 1.0,
            "error_gain": 0.0 <= self.error_gain <= 10.0,
            "dead_band": 0.0 <= self.dead_band <= 10.0,
            "target_success": 0.0 < self.target_success < 1.0,
            "success_gain": 0.0 <= self.success_gain <= 10.0,
            "max_decrease": 0.0 <= self.max_decrease <= 1.0,
            "max_increase": 0.0 <= self.max_increase <= 1.0,
            "quantile": 0.0 < self.quantile <= 1.0,
        }
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"adaptation parameter out of range: {', '.join(bad)}")

    def as_attrs(self) -> dict[str, Any]:
        return asdict(self)


def window_centres(t_end: float, window_s: float) -> FloatArray:
    """Centres (m,) s of the stretches covering [0, t_end]: m = max(1, round(t_end / w))
    equal windows."""
    m = max(1, round(t_end / window_s))
    width = t_end / m if t_end > 0 else 1.0
    return (np.arange(m) + 0.5) * width


def window_index(t: FloatArray, t_end: float, m: int) -> NDArray[np.intp]:
    """Which of m equal windows over [0, t_end] each time t (n,) s falls in (ticks after the
    end, during the final hold, belong to the last window)."""
    if t_end <= 0:
        return np.zeros(t.shape, dtype=np.intp)
    return np.clip((t / t_end * m).astype(np.intp), 0, m - 1)


def tangent_normal_error(position: FloatArray, target: FloatArray,
                         theta: FloatArray) -> FloatArray:
    """(x - mu) (n, 2) m rotated into the tangent-normal frame of eq. 7: columns (e_T, e_N)."""
    return np.einsum("nij,nj->ni", rotation(theta), position - target)


def stretch_errors(grid_t: FloatArray, sigma_t: FloatArray, sigma_n: FloatArray,
                   runs: list[tuple[FloatArray, FloatArray]], window_s: float,
                   quantile: float) -> tuple[FloatArray, FloatArray]:
    """Normalised error z per stretch and axis: the ``quantile`` of |e| / (3 sigma) over all
    runs' ticks in the window. ``grid_t`` (n,) s with sigma_t, sigma_n (n,) m is the learnt
    schedule; each run is (t (r,) s, e_TN (r, 2) m). Windows with no tick are NaN. Returns
    z_t, z_n (m,)."""
    t_end = float(grid_t[-1])
    m = window_centres(t_end, window_s).shape[0]
    per_window: list[list[FloatArray]] = [[] for _ in range(m)]
    n = grid_t.shape[0]
    dt = float(grid_t[1] - grid_t[0]) if n > 1 else 1.0
    for t, e in runs:
        if t.shape[0] == 0:
            continue
        idx = np.clip(np.rint(t / dt).astype(np.intp), 0, n - 1)
        band = 3.0 * np.column_stack([sigma_t[idx], sigma_n[idx]])
        z = np.abs(e) / np.maximum(band, 1e-12)
        w = window_index(t, t_end, m)
        for j in np.unique(w):
            per_window[j].append(z[w == j])
    z_t, z_n = np.full(m, np.nan), np.full(m, np.nan)
    for j, chunks in enumerate(per_window):
        if chunks:
            values = np.concatenate(chunks)
            z_t[j], z_n[j] = np.quantile(values, quantile, axis=0)
    return z_t, z_n


def scale_floor(grid_t: FloatArray, k_learnt: FloatArray, k_floor: float,
                window_s: float) -> FloatArray:
    """s_low (m,): min(1, k_floor / max k_L over each window); k_learnt (n,) N/m on grid_t."""
    t_end = float(grid_t[-1])
    m = window_centres(t_end, window_s).shape[0]
    w = window_index(grid_t, t_end, m)
    peak = np.zeros(m)
    np.maximum.at(peak, w, k_learnt)
    return np.minimum(1.0, k_floor / np.maximum(peak, 1e-300))


def update_scales(previous: FloatArray, z: FloatArray, success_rate: float,
                  law: AdaptationLaw, low: FloatArray) -> FloatArray:
    """One session's step of the law for one axis: previous, z, low (m,) -> new scales (m,).

    The raw step is rate-limited around ``previous``, then bounded to [low, 1] (the bounds
    win over the rate limit). Where z is NaN (no data) the scale is kept, bounded."""
    previous = np.asarray(previous, dtype=float)
    z = np.asarray(z, dtype=float)
    if not 0.0 <= success_rate <= 1.0:
        raise ValueError(f"success_rate must be in [0, 1], got {success_rate!r}")
    excess = np.maximum(0.0, np.nan_to_num(z, nan=0.0) - law.dead_band)
    raw = (law.forgetting * previous + law.error_gain * excess
           + law.success_gain * (law.target_success - success_rate))
    step = np.clip(raw - previous, -law.max_decrease, law.max_increase)
    new = np.where(np.isnan(z), previous, previous + step)
    return np.clip(new, np.minimum(low, 1.0), 1.0)


def scale_profile(grid_t: FloatArray, centres: FloatArray, scales: FloatArray) -> FloatArray:
    """s(t) (n,) on grid_t: scales (m,) interpolated linearly between window centres (held
    flat before the first and after the last)."""
    return np.interp(grid_t, centres, scales)


def adapted_stiffness(grid_t: FloatArray, k_learnt: FloatArray, centres: FloatArray,
                      scales: FloatArray, k_floor: float) -> FloatArray:
    """k (n,) N/m = min(k_L, max(k_floor, s(t) k_L)): never above the learnt k_L (n,)."""
    k_learnt = np.asarray(k_learnt, dtype=float)
    scaled = scale_profile(grid_t, centres, scales) * k_learnt
    return np.minimum(k_learnt, np.maximum(k_floor, scaled))


@dataclass(frozen=True)
class AdaptationStep:
    """The outcome of one adaptation: per-window errors and scales (m,), and the new
    stiffness (n,) N/m on the learnt schedule's grid."""

    centres: FloatArray
    z_t: FloatArray
    z_n: FloatArray
    previous_t: FloatArray
    previous_n: FloatArray
    scale_t: FloatArray
    scale_n: FloatArray
    k_t: FloatArray
    k_n: FloatArray
    success_rate: float
    n_runs: int


def adapt(grid_t: FloatArray, sigma_t: FloatArray, sigma_n: FloatArray,
          k_t_learnt: FloatArray, k_n_learnt: FloatArray,
          previous: tuple[FloatArray, FloatArray] | None,
          runs: list[tuple[FloatArray, FloatArray]], success_rate: float, k_floor: float,
          law: AdaptationLaw) -> AdaptationStep:
    """The whole step: errors per stretch, new scales per axis, the adapted k_t, k_n.

    ``previous`` are the scales (m,) the runs were made with (None: the learnt schedule, all
    ones); ``runs`` as in :func:`stretch_errors`."""
    if not (np.isfinite(k_floor) and k_floor > 0):
        raise ValueError(f"k_floor must be positive, got {k_floor!r}")
    centres = window_centres(float(grid_t[-1]), law.window_s)
    m = centres.shape[0]
    prev_t, prev_n = (np.ones(m), np.ones(m)) if previous is None else previous
    if prev_t.shape != (m,) or prev_n.shape != (m,):
        raise ValueError(f"previous scales must have shape ({m},)")
    z_t, z_n = stretch_errors(grid_t, sigma_t, sigma_n, runs, law.window_s, law.quantile)
    s_t = update_scales(prev_t, z_t, success_rate, law,
                        scale_floor(grid_t, k_t_learnt, k_floor, law.window_s))
    s_n = update_scales(prev_n, z_n, success_rate, law,
                        scale_floor(grid_t, k_n_learnt, k_floor, law.window_s))
    return AdaptationStep(
        centres, z_t, z_n, np.asarray(prev_t, float), np.asarray(prev_n, float), s_t, s_n,
        adapted_stiffness(grid_t, k_t_learnt, centres, s_t, k_floor),
        adapted_stiffness(grid_t, k_n_learnt, centres, s_n, k_floor),
        float(success_rate), len(runs))

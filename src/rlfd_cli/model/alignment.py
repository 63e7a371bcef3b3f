"""Temporal alignment of demonstrations to a canonical time (docs/method.md, "Alignment").

Demonstrations of one movement differ in pace and hesitate; fitted over raw time, those
differences are read as spatial spread. Here every demonstration gets a strictly increasing
warp tau_j(t): its own time t (s, from its first sample) -> canonical time tau (s), with
tau_j(0) = 0 and tau_j(T_j) = T_c, the demonstrations' mean duration.

Method: DBA (DTW barycentre averaging, Petitjean et al. 2011) with a slope-constrained DTW:

* the DTW step pattern is Sakoe and Chiba's symmetric P = 1/2 (steps (1,1), (1,2), (2,1),
  (1,3), (3,1) with the usual weights, normalised by n + m): the local slope of a warp stays
  in [1/3, 3], so a hesitation (the hand at rest) is absorbed by running the demonstration up
  to 3x faster than canonical time there, yet no stretch of a demonstration is ever folded onto
  one canonical instant nor one instant stretched over a stretch of canonical time;
* a Sakoe-Chiba band |i/(n-1) - j/(m-1)| <= BAND on the normalised diagonal keeps the warp
  from matching the start of one demonstration with the end of another;
* positions (m) are compared by squared Euclidean distance, at ALIGN_RATE_HZ (movements have
  no content above a few Hz, and warps are smoothed over SMOOTH_SAMPLES samples).

The DTW is written here, vectorised over a batch of (demonstration, template) pairs and over
the demonstration's samples, looping over template samples only (each step of the pattern
advances both indices, so one template column depends only on the three before it). That one
recurrence serves the fit on all demonstrations and every held-out fold at once (the folds'
templates are built without their held-out demonstration). dtw-python has the same step
pattern but costs ~20 ms a pair here (about 3 s a fit); dtaidistance's C DTW is fast but has
no hard slope constraint, on which the warps' strict monotonicity rests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.model.workspace import workspace

#: Samples per second at which demonstrations are compared (Hz).
ALIGN_RATE_HZ = 25.0
#: Sakoe-Chiba band half-width on the normalised diagonal (share of the movement).
BAND = 0.25
#: The steepest and shallowest local slope the step pattern allows (canonical s per demo s).
SLOPE_MAX = 3.0
SLOPE_MIN = 1.0 / 3.0
#: Warps are smoothed by a moving average over this many alignment samples (odd); with the
#: step pattern (at most 3 demonstration samples on one template sample) it makes the warp
#: strictly increasing.
SMOOTH_SAMPLES = 5
#: DBA stops when the mean DTW cost falls by less than this share, or after DBA_MAX_ITER
#: (on paced and hesitating demonstrations the cost is within 2 % of its limit after 3).
DBA_TOL = 1e-2
DBA_MAX_ITER = 6
#: A demonstration is flagged when its warp runs faster or slower than canonical time by this
#: ratio over FLAG_WINDOW_S (the pattern's limit is 3), or its time shift reaches this share
#: of the band.
FLAG_RATE = 2.5
FLAG_WINDOW_S = 1.0
FLAG_BAND_SHARE = 0.9

# The step pattern: for each step, the predecessor offset (di, dj) and the cells it adds
# (offsets from (i, j), with their weights). Symmetric P = 1/2 (Sakoe & Chiba 1978).
_STEPS: tuple[tuple[tuple[int, int], tuple[tuple[int, int, float], ...]], ...] = (
    ((1, 1), ((0, 0, 2.0),)),
    ((1, 2), ((0, 1, 2.0), (0, 0, 1.0))),
    ((1, 3), ((0, 2, 2.0), (0, 1, 1.0), (0, 0, 1.0))),
    ((2, 1), ((1, 0, 2.0), (0, 0, 1.0))),
    ((3, 1), ((2, 0, 2.0), (1, 0, 1.0), (0, 0, 1.0))),
)


class AlignmentError(ValueError):
    """Demonstrations that no warp within the slope limits and the band can align."""


@dataclass(frozen=True)
class Paths:
    """Warping paths of a batch of pairs: for pair b the cells (rows[b], cols[b]) (query
    sample, template sample; unordered) of its path from (0, 0) to (n_b - 1, m_b - 1);
    cost (B,) the normalised DTW cost (sum of weighted squared distances / (n + m), m^2)."""

    rows: list[NDArray[np.int64]]
    cols: list[NDArray[np.int64]]
    cost: NDArray[np.float64]


#: Pad rows and columns of +inf before index 0: the shifts i - 1..i - 3 need no bounds checks.
_PAD = 3


def _local_costs(queries: list[NDArray], templates: list[NDArray], band: float):
    """d (M + 3, B, N + 3): squared distances of query rows to template columns, +inf in the
    pads, beyond each pair's lengths and outside the band (so no path enters those cells)."""
    n = np.array([q.shape[0] for q in queries])
    m = np.array([r.shape[0] for r in templates])
    big_n, big_m = int(n.max()), int(m.max())
    d = workspace("dtw_d", (big_m + _PAD, len(queries), big_n + _PAD), np.float32)
    d.fill(np.inf)
    outside: dict[tuple[int, int], NDArray[np.bool_]] = {}  # the band's mask per shape
    for b, (q, r) in enumerate(zip(queries, templates, strict=True)):
        cost = (np.einsum("jd,jd->j", r, r)[:, None] + np.einsum("id,id->i", q, q)[None]
                - 2.0 * r @ q.T)  # (m_b, n_b)
        shape = (int(m[b]), int(n[b]))
        if shape not in outside:
            rel = np.abs(np.arange(m[b])[:, None] / max(m[b] - 1, 1)
                         - np.arange(n[b])[None] / max(n[b] - 1, 1))
            outside[shape] = rel > band
        cost[outside[shape]] = np.inf
        d[_PAD: _PAD + m[b], b, _PAD: _PAD + n[b]] = np.maximum(cost, 0.0)
    return d, n, m


def dtw_batch(queries: list[NDArray[np.float64]], templates: list[NDArray[np.float64]],
              band: float = BAND) -> Paths:
    """Slope-constrained (symmetric P = 1/2), banded DTW of queries[b] (n_b, D) against
    templates[b] (m_b, D), all pairs in one recurrence over template columns. Raises
    ValueError when a pair has no path (lengths beyond the pattern's slopes 1/3..3, or a band
    too narrow for them).

    g(i, j) = d(i, j) + min(g(i-1, j-1) + d(i, j),
                            g(i-1, j-2) + 2 d(i, j-1),
                            g(i-1, j-3) + 2 d(i, j-2) + d(i, j-1),
                            g(i-2, j-1) + 2 d(i-1, j),
                            g(i-3, j-1) + 2 d(i-2, j) + d(i-1, j)),  g(0, 0) = 2 d(0, 0).
    """
    d, n, m = _local_costs(queries, templates, band)
    d2 = np.multiply(d, 2.0, out=workspace("dtw_d2", d.shape, np.float32))
    p = _PAD
    g = workspace("dtw_g", d.shape, np.float32)
    g.fill(np.inf)
    g[p, :, p] = 2.0 * d[p, :, p]
    # Each column flattened over (pair, row): the 3 +inf pad rows before every pair's row 0
    # make a shift by 1..3 along the flat column a shift in the pair's own rows, and adding
    # d (+inf on the pads) keeps the pads at +inf. All slices are contiguous.
    cols, flat = d.shape[0], d.shape[1] * d.shape[2]
    df, d2f, gf = d.reshape(cols, flat), d2.reshape(cols, flat), g.reshape(cols, flat)
    s0, s1, s2, s3 = slice(3, flat), slice(2, flat - 1), slice(1, flat - 2), slice(0, flat - 3)
    # Which step each cell came by (the first of equal candidates, as argmin), kept for the
    # way back; the candidates are summed in the recurrence's order.
    steps = workspace("dtw_steps", (cols, flat), np.int8)
    steps.fill(0)
    cand = np.empty((len(_STEPS), flat - 3), dtype=np.float32)
    better = np.empty(flat - 3, dtype=bool)
    for c in range(p + 1, cols):
        d0, g1 = df[c], gf[c - 1]
        np.add(g1[s1], d0[s0], out=cand[0])
        np.add(gf[c - 2][s1], d2f[c - 1][s0], out=cand[1])
        np.add(gf[c - 3][s1], d2f[c - 2][s0], out=cand[2])
        cand[2] += df[c - 1][s0]
        np.add(g1[s2], d2f[c][s1], out=cand[3])
        np.add(g1[s3], d2f[c][s2], out=cand[4])
        cand[4] += d0[s1]
        best, step = gf[c][s0], steps[c, 3:]
        best[:] = cand[0]
        for k in range(1, len(_STEPS)):  # strictly better only: ties keep the first step
            np.less(cand[k], best, out=better)
            np.copyto(step, k, where=better)
            np.minimum(best, cand[k], out=best)
        best += d0[s0]
    pairs = np.arange(len(queries))
    final = g[p + m - 1, pairs, p + n - 1]
    if not np.all(np.isfinite(final)):
        bad = int(np.flatnonzero(~np.isfinite(final))[0])
        raise AlignmentError(f"no time warp within the local pace limits {SLOPE_MIN:.2f}.."
                             f"{SLOPE_MAX:g}x and the band {band:g} aligns {n[bad]} samples "
                             f"with {m[bad]}")
    # Back from (n - 1, m - 1), pair by pair, by the steps recorded on the way.
    steps3 = steps.reshape(d.shape)
    rows_out, cols_out = [], []
    for b in pairs:
        i, j = int(n[b]) - 1 + p, int(m[b]) - 1 + p
        column = steps3[:, b, :]
        ci, cj = [i - p], [j - p]
        while i > p or j > p:
            (di, dj), cells = _STEPS[column[j, i]]
            for oi, oj, _ in cells[:-1]:  # the step's cells other than (i, j)
                ci.append(i - oi - p)
                cj.append(j - oj - p)
            i -= di
            j -= dj
            ci.append(i - p)
            cj.append(j - p)
        rows_out.append(np.array(ci, dtype=np.int64))
        cols_out.append(np.array(cj, dtype=np.int64))
    return Paths(rows_out, cols_out, final / (n + m))


def resample(t: NDArray[np.float64], x: NDArray[np.float64], count: int) -> NDArray:
    """x (n, D) sampled at t (n,) s, linearly interpolated at ``count`` equally spaced times
    from t[0] to t[-1]: (count, D)."""
    grid = np.linspace(t[0], t[-1], count)
    return np.column_stack([np.interp(grid, t, x[:, c]) for c in range(x.shape[1])])


def warp_from_path(rows: NDArray[np.int64], cols: NDArray[np.int64], n: int,
                   m: int) -> NDArray[np.float64]:
    """The strictly increasing map query sample i -> template sample position (n,), from
    0 to m - 1: the mean template index of each query sample's cells, smoothed by a moving
    average over SMOOTH_SAMPLES with odd reflection at both ends (which keeps the start
    fixed), then scaled so that the last sample maps to m - 1."""
    g = np.bincount(rows, weights=cols, minlength=n) / np.bincount(rows, minlength=n)
    h = SMOOTH_SAMPLES // 2
    if n > 2 * h + 1:
        padded = np.concatenate([2 * g[0] - g[h:0:-1], g, 2 * g[-1] - g[-2:-h - 2:-1]])
        f = np.convolve(padded, np.ones(SMOOTH_SAMPLES) / SMOOTH_SAMPLES, mode="valid")
    else:
        f = g.copy()
    f -= f[0]
    return f * ((m - 1) / f[-1]) if f[-1] > 0 else np.linspace(0.0, m - 1, n)


@dataclass(frozen=True)
class Warp:
    """One demonstration's warp as knots: its time t (k,) s from its first sample and the
    canonical time tau (k,) s, both strictly increasing; tau(0) = 0, tau(T_j) = T_c. Between
    knots the warp is linear."""

    t: NDArray[np.float64]
    tau: NDArray[np.float64]

    def __call__(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """Canonical time (s) of times t (s, from the demonstration's start)."""
        return np.interp(t, self.t, self.tau)

    def inverse(self, tau: NDArray[np.float64]) -> NDArray[np.float64]:
        """The demonstration's time (s) at canonical times tau (s)."""
        return np.interp(tau, self.tau, self.t)


@dataclass(frozen=True)
class Alignment:
    """The warps of all demonstrations (the fit on all of them), the canonical duration T_c
    (s), the template (m, 2) m on the canonical grid, and for each held-out fold g the warps of
    every demonstration to the template built without demonstration g (None without folds)."""

    warps: list[Warp]
    t_canonical: float
    template: NDArray[np.float64]
    fold_warps: list[list[Warp]] | None
    iterations: int


def _knots(t: NDArray, idx: NDArray[np.int64], f: NDArray, m: int, t_c: float) -> Warp:
    tk = t[idx] - t[0]
    tau = f * (t_c / (m - 1))
    tau[-1] = t_c
    return Warp(tk, tau)


def align(times: list[NDArray[np.float64]], positions: list[NDArray[np.float64]], *,
          folds: bool = True, rate_hz: float = ALIGN_RATE_HZ, band: float = BAND) -> Alignment:
    """DBA of the demonstrations (times (n_j,) s, positions (n_j, 2) m) and, with ``folds``,
    of every set leaving one out (in the same batched DTW). Each template starts as the mean
    of the demonstrations rescaled to their mean duration (canonical duration T_c, on a grid of
    round(T_c * rate_hz) + 1 samples), then DBA iterates: align every demonstration, replace
    each template sample by the mean of the samples aligned to it. A held-out demonstration is
    aligned to its fold's template after it has converged, never used to build it."""
    n_demo = len(times)
    durations = np.array([t[-1] - t[0] for t in times])
    idx = [np.unique(np.round(np.linspace(0, len(t) - 1,
                                          max(2, round((t[-1] - t[0]) * rate_hz) + 1)))
                     .astype(np.int64)) for t in times]
    q = [x[i] for x, i in zip(positions, idx, strict=True)]
    sets = [list(range(n_demo))]
    if folds and n_demo >= 2:
        sets += [[d for d in range(n_demo) if d != g] for g in range(n_demo)]
    t_c = [float(durations[s].mean()) for s in sets]
    m = [max(2, round(tc * rate_hz) + 1) for tc in t_c]
    templates = [np.mean([resample(times[d][idx[d]], q[d], m[k]) for d in s], axis=0)
                 for k, s in enumerate(sets)]
    # Each set iterates until its own cost stops falling (so that nothing of a held-out
    # demonstration, not even the number of iterations, reaches its fold's template).
    previous = np.full(len(sets), np.inf)
    active = list(range(len(sets)))
    iterations = 0
    while active and iterations < DBA_MAX_ITER:
        iterations += 1
        pairs = [(k, d) for k in active for d in sets[k]]
        paths = dtw_batch([q[d] for _, d in pairs], [templates[k] for k, _ in pairs], band)
        sums = {k: np.zeros((m[k], q[0].shape[1])) for k in active}
        counts = {k: np.zeros(m[k]) for k in active}
        cost = dict.fromkeys(active, 0.0)
        for p, (k, d) in enumerate(pairs):
            np.add.at(sums[k], paths.cols[p], q[d][paths.rows[p]])
            counts[k] += np.bincount(paths.cols[p], minlength=m[k])
            cost[k] += float(paths.cost[p]) / len(sets[k])
        for k in active:
            templates[k] = sums[k] / counts[k][:, None]
        still = []
        for k in active:
            if not (np.isfinite(previous[k])
                    and previous[k] - cost[k] <= DBA_TOL * previous[k]):
                still.append(k)
            previous[k] = cost[k]
        active = still
    final = [(k, d) for k in range(len(sets)) for d in range(n_demo)]
    paths = dtw_batch([q[d] for _, d in final], [templates[k] for k, _ in final], band)
    warps: list[list[Warp | None]] = [[None] * n_demo for _ in sets]
    for p, (k, d) in enumerate(final):
        f = warp_from_path(paths.rows[p], paths.cols[p], len(idx[d]), m[k])
        warps[k][d] = _knots(times[d], idx[d], f, m[k], t_c[k])
    full = [w for w in warps[0] if w is not None]
    fold_warps = [[w for w in ws if w is not None] for ws in warps[1:]] if len(sets) > 1 \
        else None
    return Alignment(full, t_c[0], templates[0], fold_warps, iterations)


@dataclass(frozen=True)
class WarpRange:
    """How far one warp departs from canonical time: the slowest and fastest local rate
    d tau / dt over FLAG_WINDOW_S windows (1: canonical pace; > 1: the demonstration moved
    faster than canonical time there; < 1: slower, e.g. a hesitation), the largest shift
    |tau(t) - t T_c / T_j| (s) from a uniform rescaling, and whether it is extreme."""

    rate_min: float
    rate_max: float
    shift_max_s: float
    extreme: bool


def warp_range(warp: Warp, band: float = BAND) -> WarpRange:
    """The :class:`WarpRange` of a warp (windows of FLAG_WINDOW_S, or the whole warp)."""
    t, tau = warp.t, warp.tau
    span = min(FLAG_WINDOW_S, float(t[-1]))
    start = np.arange(0.0, t[-1] - span + 1e-12, span / 4)
    rate = (warp(start + span) - warp(start)) / span
    shift = np.abs(tau - t * (tau[-1] / t[-1]))
    share = float(shift.max() / (band * tau[-1])) if tau[-1] > 0 else 0.0
    extreme = bool(rate.max() >= FLAG_RATE or rate.min() <= 1.0 / FLAG_RATE
                   or share >= FLAG_BAND_SHARE)
    return WarpRange(float(rate.min()), float(rate.max()), float(shift.max()), extreme)

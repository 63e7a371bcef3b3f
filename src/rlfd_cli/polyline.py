"""The nearest point of a path: pure numpy, shared by the check's scoring
(:mod:`rlfd_cli.sim.montecarlo`, the robot's distance to the mean path in space) and the
run metrics (:mod:`rlfd_cli.metrics`, the band across the path). Lengths in m."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def path_distance(x1: FloatArray, x2: FloatArray, mu: FloatArray, every: int = 25,
                  block: int = 512) -> FloatArray:
    """Distance (m) of each point (x1, x2) (any shape) to the mean path mu (n, 2) m as a
    curve in space: the polyline through every ``every``-th sample (25 ms: chords of at most
    a few mm, whose sagitta on the sample paths is below 0.1 mm), nearest vertex by brute
    force (:func:`nearest_vertex`), then the exact distance to the two segments at that
    vertex. NaN points give NaN. In blocks of ``block`` points."""
    v = mu[::every]
    if (mu.shape[0] - 1) % every:
        v = np.vstack([v, mu[-1:]])
    pts = np.stack([np.ravel(x1), np.ravel(x2)], axis=-1)
    out = np.full(pts.shape[0], np.nan)
    ok = np.flatnonzero(np.isfinite(pts).all(axis=1))
    last = v.shape[0] - 1
    for a in range(0, ok.shape[0], block):
        rows = ok[a:a + block]
        p = pts[rows]
        k = nearest_vertex(p, v)
        best = np.sqrt((p[:, 0] - v[k, 0]) ** 2 + (p[:, 1] - v[k, 1]) ** 2)
        for lo, hi in ((np.maximum(k - 1, 0), k), (k, np.minimum(k + 1, last))):
            a0, seg = v[lo], v[hi] - v[lo]
            length2 = np.einsum("ij,ij->i", seg, seg)
            u = np.einsum("ij,ij->i", p - a0, seg) / np.where(length2 > 0, length2, 1.0)
            foot = a0 + np.clip(u, 0.0, 1.0)[:, None] * seg
            best = np.minimum(best, np.hypot(*(p - foot).T))
        out[rows] = best
    return out.reshape(np.shape(x1))


def nearest_vertex(p: FloatArray, v: FloatArray, chunk: int = 16) -> NDArray[np.intp]:
    """For each of the finite points ``p`` (m, 2) the index of its nearest vertex of ``v``
    (nv, 2), as the brute-force argmin of (p - v)^2 summed over the axes (the first of
    equals), without every distance: vertices in chunks of ``chunk``, a chunk's bounding
    box bounds its squared distances from below, one vertex per chunk from above, and only
    the chunks whose bound can reach the best vertex's (with a relative slack far above
    rounding) are measured, in index order."""
    nv = v.shape[0]
    count = -(-nv // chunk)
    pad = np.full((count * chunk - nv, 2), np.inf)
    vc = np.vstack([v, pad]).reshape(count, chunk, 2)  # padded vertices never nearest
    box_lo = np.where(np.isfinite(vc), vc, np.inf).min(axis=1)  # (count, 2)
    box_hi = np.where(np.isfinite(vc), vc, -np.inf).max(axis=1)
    dx = np.maximum(np.maximum(box_lo[None, :, 0] - p[:, :1], p[:, :1] - box_hi[None, :, 0]),
                    0.0)
    dy = np.maximum(np.maximum(box_lo[None, :, 1] - p[:, 1:], p[:, 1:] - box_hi[None, :, 1]),
                    0.0)
    lower = dx * dx + dy * dy  # (m, count)
    first = v[::chunk]  # each chunk's first vertex: an upper bound of the nearest
    upper = ((p[:, :1] - first[None, :, 0]) ** 2 + (p[:, 1:] - first[None, :, 1]) ** 2).min(
        axis=1)
    rows, chunks = np.nonzero(lower <= upper[:, None] * (1.0 + 1e-9))  # row-major order
    pv = vc[chunks]  # (pairs, chunk, 2)
    d2 = (p[rows, :1] - pv[..., 0]) ** 2 + (p[rows, 1:] - pv[..., 1]) ** 2
    local = np.argmin(d2, axis=1)
    pair_min = d2[np.arange(rows.shape[0]), local]
    starts = np.flatnonzero(np.diff(rows, prepend=-1))  # every point has a pair
    point_min = np.minimum.reduceat(pair_min, starts)
    is_min = pair_min == np.repeat(point_min, np.diff(np.append(starts, rows.shape[0])))
    pick = np.minimum.reduceat(np.where(is_min, np.arange(rows.shape[0]), rows.shape[0]),
                               starts)
    return chunks[pick] * chunk + local[pick]

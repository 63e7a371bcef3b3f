"""The one EM engine: batched, weighted EM for mixtures over P frames of (t, y1..y_{D-1}).

A plain GMM is the case P = 1 with the identity frame; the task-parameterised GMM
(:mod:`rlfd_cli.model.tpgmm`) sees every sample in P frames. Component k has a weight pi_k and,
per frame p, a Gaussian N(mu_kp, Sigma_kp) over D columns whose column 0 is time (the same in
every frame: frames do not transform time). The E-step is tempered with frame weights
w_p = 1/P, log r_ik = log pi_k + sum_p w_p log N(z_i^(p) | mu_kp, Sigma_kp) + const (for
P = 1 the plain E-step); the M-step is the usual per-frame weighted mean and covariance with
the covariance floor REG_COVAR on every frame's diagonal (standardised units).

Both steps are one matrix product with the samples' joint sufficient statistics
(:func:`joint_features`: 1, t, t^2, then per frame y_a, t y_a, y_a y_b): one BLAS call a
step. A *batch* of B fits shares the samples but weights them differently (the fit on all
demonstrations and the leave-one-demonstration-out fits with weight 0 on the held-out one),
or has one sample set per fit (aligned in time without the held-out demonstration). Each fit
runs SHORT_EM_ITER iterations from several starts (:class:`Starts`), the best to convergence;
K grows from 1, each K starting, among others, from the K-1 fit split, so the training
likelihood cannot fall as K grows. Fit b draws only from default_rng(seed * 1009 + b), so
any split of the batch over processes, or a stop of the sweep, changes no fit.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rlfd_cli import interrupts
from rlfd_cli.model.workspace import workspace

#: Covariance floor added to the diagonal in standardised units (variance / column variance).
#: For a 0.1 m spread of positions this is (0.1 mm)^2: below a rehabilitation robot's encoder
#: resolution, so it never hides demonstrated variability, yet keeps every component invertible.
REG_COVAR = 1e-6
#: EM convergence: change of the mean log-likelihood per sample (nats) between iterations.
EM_TOL = 1e-4
EM_MAX_ITER = 300
#: Iterations every start runs before only the best start of each fit goes on ("short EM").
SHORT_EM_ITER = 8
#: exp(x) of a float64 below this is exactly 0.0 (the smallest subnormal is exp(-744.44), and
#: half of it, exp(-745.13), the rounding boundary).
UNDERFLOW = -746.0
#: Above this many (fits x samples x max K x frames) the fits are split over two processes.
PARALLEL_WORK = 150_000


@dataclass
class Params:
    """B mixtures of K components over P frames of D columns: weights (B, K), means
    (B, K, P, D), covs (B, K, P, D, D), in standardised units."""

    weights: NDArray[np.float64]
    means: NDArray[np.float64]
    covs: NDArray[np.float64]

    def take(self, idx: NDArray[np.int64]) -> Params:
        return Params(self.weights[idx], self.means[idx], self.covs[idx])

    def copy(self) -> Params:
        return Params(self.weights.copy(), self.means.copy(), self.covs.copy())


def stack(parts: list[Params]) -> Params:
    """The fits of several batches as one batch, in order."""
    return Params(np.concatenate([q.weights for q in parts]),
                  np.concatenate([q.means for q in parts]),
                  np.concatenate([q.covs for q in parts]))


# -- sufficient statistics -------------------------------------------------------------------
def pairs(d: int) -> list[tuple[int, int]]:
    """The products z_i z_j, i <= j, of D columns, in feature order."""
    return [(i, j) for i in range(d) for j in range(i, d)]


def frame_features(z: NDArray) -> NDArray:
    """[1, z_i, z_i z_j (i <= j)] (..., 1 + D + D(D+1)/2) of samples z (..., D): the
    sufficient statistics of a D-dimensional Gaussian."""
    d = z.shape[-1]
    quad = np.stack([z[..., i] * z[..., j] for i, j in pairs(d)], axis=-1)
    return np.concatenate([np.ones((*z.shape[:-1], 1)), z, quad], axis=-1)


@functools.cache
def joint_index(n_frames: int, d: int) -> NDArray[np.int64]:
    """Where each frame's features (:func:`frame_features`) sit among the joint features
    (P, F): the columns 1, t, t t are the same in every frame and kept once (joint columns
    0, 1, 2); frame p's other F - 3 follow in its own order. Cached (every E- and M-step
    asks) and read-only."""
    f = 1 + d + d * (d + 1) // 2
    own = f - 3
    idx = np.empty((n_frames, f), dtype=np.int64)
    tt = 1 + d  # position of t t among a frame's features (the first pair)
    for p in range(n_frames):
        cols = iter(range(3 + own * p, 3 + own * (p + 1)))
        idx[p] = [0 if c == 0 else 1 if c == 1 else 2 if c == tt else next(cols)
                  for c in range(f)]
    idx.flags.writeable = False
    return idx


def joint_features(z: NDArray) -> NDArray:
    """The joint statistics (..., N, 3 + P (F - 3)) of standardised frame samples z
    (..., P, N, D) whose time column is the same in every frame."""
    n_frames, d = z.shape[-3], z.shape[-1]
    idx = joint_index(n_frames, d)
    f = idx.shape[1]
    out = np.empty((*z.shape[:-3], z.shape[-2], 3 + (f - 3) * n_frames))
    for p in range(n_frames):
        out[..., idx[p]] = frame_features(z[..., p, :, :])
    return out


def coefficients(p: Params) -> NDArray:
    """The tempered log density as one linear map of the joint features: (B, K, J) with
    coef . phi(z_n) = log pi_k + sum_p w_p log N(z_n^(p) | mu_kp, Sigma_kp).

    (z - m)^T P (z - m) = sum_ij P_ij z_i z_j - 2 z^T P m + m^T P m is linear in phi. In
    standardised units z = O(1), so even at the covariance floor (P ~ 1e6) the expansion
    loses no more than ~1e-9 of the distance."""
    b, k, n_frames, d = p.means.shape
    chol = np.linalg.cholesky(p.covs)
    log_det = 2.0 * np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(-1)  # (B, K, P)
    prec = np.linalg.inv(p.covs)
    pm = np.einsum("bkpij,bkpj->bkpi", prec, p.means)
    prs = pairs(d)
    coef = np.empty((b, k, n_frames, 1 + d + len(prs)))
    coef[..., 0] = (np.einsum("bkpi,bkpi->bkp", p.means, pm) + d * math.log(2.0 * math.pi)
                    + log_det)
    coef[..., 1:1 + d] = -2.0 * pm
    for c, (i, j) in enumerate(prs):
        coef[..., 1 + d + c] = prec[..., i, j] * (1.0 if i == j else 2.0)
    coef *= -0.5 / n_frames
    idx = joint_index(n_frames, d)
    joint = np.zeros((b, k, 3 + (idx.shape[1] - 3) * n_frames))
    for f, cols in enumerate(idx):
        joint[..., cols] += coef[..., f, :]
    with np.errstate(divide="ignore"):
        joint[..., 0] += np.log(p.weights)
    return joint


def log_components(phis: NDArray, p: Params, out: NDArray | None = None,
                   phis_t: NDArray | None = None) -> NDArray:
    """log pi_k + tempered log N (B, K, N) of joint features phis (N, J) shared by the batch
    or (B, N, J) one set per fit (written into ``out`` when given). ``phis_t``: the (B, J, N)
    C-contiguous transpose of 3-D phis when the caller keeps one (the product then runs
    about twice as fast, with the same bits)."""
    coef = coefficients(p)
    b, k, _ = coef.shape
    n = phis.shape[-2]
    if out is None:
        out = np.empty((b, k, n))
    if phis.ndim == 3:
        # With K = 1 the product is matrix-vector, whose sums BLAS orders by layout: the
        # transpose is used from K = 2 on, where both layouts give the same bits.
        return np.matmul(coef, np.swapaxes(phis, 1, 2) if phis_t is None or k == 1
                         else phis_t, out=out)
    np.matmul(coef.reshape(b * k, -1), phis.T, out=out.reshape(b * k, n))
    return out


def e_step(phis: NDArray, p: Params, w: NDArray | None = None,
           out: NDArray | None = None,
           phis_t: NDArray | None = None) -> tuple[NDArray, NDArray]:
    """Responsibilities (B, K, N), times the sample weights w (B, N) when given, and the
    per-sample log-likelihood (B, N). ``out``: a reused (B, K, N) buffer (fresh megabyte
    arrays cost more in page faults than the arithmetic); ``phis_t``: :func:`log_components`."""
    b, k = p.weights.shape
    shape = (b, k, phis.shape[-2])
    lp = log_components(phis, p, workspace("em_log_components", shape, np.float64), phis_t)
    top = lp.max(axis=1, keepdims=True)
    lp -= top
    # exp is exactly 0.0 below UNDERFLOW, but libm's underflow path costs ~5x a normal exp and
    # most of (B, K, N) lies there: only the rest is exponentiated (bit for bit the same).
    keep = np.greater_equal(lp, UNDERFLOW, out=workspace("em_keep", shape, np.bool_))
    r = np.empty(shape) if out is None else out
    r.fill(0.0)
    np.exp(lp, out=r, where=keep)
    total = r.sum(axis=1, keepdims=True)
    lse = top[:, 0] + np.log(total[:, 0])
    if w is None:
        r /= total
    else:
        r *= w[:, None, :] / total
    return r, lse


def m_step(phis: NDArray, r: NDArray, w_sum: NDArray, n_frames: int, d: int) -> Params:
    """Per-frame M-step from weighted responsibilities r (B, K, N) (w_sum (B,) the weights'
    totals): one matrix product for all frames, the floor REG_COVAR on every covariance."""
    b, k, n = r.shape
    idx = joint_index(n_frames, d)
    stats = (np.matmul(r, phis) if phis.ndim == 3
             else (r.reshape(b * k, n) @ phis).reshape(b, k, -1))[..., idx]  # (B, K, P, F)
    nk = stats[..., 0, 0] + 10 * np.finfo(float).eps  # (B, K)
    means = stats[..., 1:1 + d] / nk[..., None, None]
    second = np.empty((b, k, n_frames, d, d))
    for c, (i, j) in enumerate(pairs(d)):
        second[..., i, j] = second[..., j, i] = stats[..., 1 + d + c] / nk[..., None]
    covs = second - means[..., :, None] * means[..., None, :] + REG_COVAR * np.eye(d)
    return Params(nk / w_sum[:, None], means, covs)


def mean_loglik(w: NDArray, lse: NDArray) -> NDArray:
    """The mean log-likelihood per (weighted) sample (B,)."""
    return (w * lse).sum(axis=1) / w.sum(axis=1)


def _rows(phis: NDArray, idx: NDArray) -> NDArray:
    return phis if phis.ndim == 2 else phis[idx]


def em(phis: NDArray, w: NDArray, p: Params, max_iter: int,
       tol: float = EM_TOL) -> tuple[Params, NDArray]:
    """EM on every fit of the batch until each converges (or max_iter); returns the
    parameters and the mean log-likelihood per (weighted) sample (B,) of the parameters
    returned."""
    b, k = p.weights.shape
    n_frames, d = p.means.shape[2:]
    w_sum = w.sum(axis=1)
    ll = np.full(b, -np.inf)
    active = np.arange(b)
    buffer = workspace("em_lp", (b, k, phis.shape[-2]), np.float64)
    ph = phis
    # One set of samples per fit: their transpose once, for the E-step's product.
    phis_t = np.ascontiguousarray(np.swapaxes(phis, 1, 2)) if phis.ndim == 3 else None
    ph_t = phis_t
    for _ in range(max_iter):
        if ph.shape[0] != active.size and phis_t is not None:  # fits converged: rows go
            ph, ph_t = phis[active], phis_t[active]
        r, lse = e_step(ph, p.take(active), w[active], buffer[:active.size], ph_t)
        new_ll = mean_loglik(w[active], lse)
        done = np.abs(new_ll - ll[active]) < tol
        ll[active] = new_ll
        new = m_step(ph, r, w_sum[active], n_frames, d)
        p.weights[active], p.means[active], p.covs[active] = new.weights, new.means, new.covs
        active = active[~done]
        if active.size == 0:
            break
    _, lse = e_step(phis, p, out=buffer, phis_t=phis_t)
    return p, mean_loglik(w, lse)


# -- starts ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Starts:
    """Which starts each K > 1 begins from, besides the equal-duration time split.

    ``split``: how the K-1 fit grows: "axis" replaces a component by two halves at +-0.5 sd
    along its principal axis in each frame (the plain model's: one frame has one axis);
    "samples" splits the component's samples by the sign of their projection on its
    principal axis in joint coordinates (all frames split the same samples, which per-frame
    axes would not). ``kmeans_all``: k-means++ for every fit (True) or only for the fit on
    all demonstrations (False; measured on demonstrations through two gaps it won 3 of 176
    races, so the held-out fits skip it)."""

    split: str = "axis"
    kmeans_all: bool = True


def _from_resp(phis: NDArray, w: NDArray, resp: NDArray, n_frames: int, d: int) -> Params:
    """Parameters from responsibilities (B, K, N) (one M-step); a component with fewer than
    4 weighted samples falls back to all the data with a small weight."""
    empty = (resp * w[:, None, :]).sum(axis=2) < 4
    resp = resp.copy()
    resp[empty] = 1.0
    p = m_step(phis, resp * w[:, None, :], w.sum(axis=1), n_frames, d)
    p.weights = np.where(empty, 1e-3, p.weights)
    p.weights /= p.weights.sum(axis=1, keepdims=True)
    return p


def _one_hot(labels: NDArray, k: int) -> NDArray:
    return (labels[:, None, :] == np.arange(k)[None, :, None]).astype(float)


def _time_labels(t: NDArray, k: int) -> NDArray:
    edges = np.linspace(t.min(), t.max(), k + 1)
    return np.clip(np.searchsorted(edges, t, side="right") - 1, 0, k - 1)


def time_split_labels(z_time: NDArray, shape: tuple[int, int], k: int) -> NDArray:
    """K equal-duration time slices (B, N) of standardised times (N,) or (B, N): the usual
    start for time-indexed LfD models, each component on its own stretch of the movement."""
    if z_time.ndim == 2:
        return np.stack([_time_labels(t, k) for t in z_time])
    return np.broadcast_to(_time_labels(z_time, k), shape)


def kmeanspp_labels(z: NDArray, w: NDArray, k: int,
                    rngs: list[np.random.Generator]) -> NDArray[np.int64]:
    """k-means++ seeding (D^2 sampling over each fit's weighted samples, fit b drawing from
    rngs[b]), then nearest-centre labels (B, N); z (N, C) shared or (B, N, C) per fit."""
    b, n = w.shape
    labels = np.empty((b, n), dtype=np.int64)
    for i in range(b):
        zi = z if z.ndim == 2 else z[i]
        rng = rngs[i]
        prob = w[i] / w[i].sum()
        centres = [zi[rng.choice(n, p=prob)]]
        d2 = ((zi - centres[0]) ** 2).sum(axis=1)
        for _ in range(1, k):
            q = d2 * w[i]
            total = q.sum()
            centres.append(zi[rng.choice(n, p=q / total if total > 0 else prob)])
            d2 = np.minimum(d2, ((zi - centres[-1]) ** 2).sum(axis=1))
        c_arr = np.array(centres)
        labels[i] = ((zi[:, None, :] - c_arr[None]) ** 2).sum(axis=2).argmin(axis=1)
    return labels


def _axis_split(p: Params, which: NDArray[np.int64]) -> Params:
    """Component ``which[b]`` of fit b replaced by two halves placed at +-0.5 sd along its
    principal axis in every frame, their variance along that axis shrunk by 3/4 (together
    they keep the component's mean and covariance)."""
    rows = np.arange(p.weights.shape[0])
    cov = p.covs[rows, which]  # (B, P, D, D)
    vals, vecs = np.linalg.eigh(cov)
    lam, v = vals[..., -1], vecs[..., :, -1]  # (B, P), (B, P, D)
    delta = 0.5 * np.sqrt(lam)[..., None] * v
    half_cov = cov - 0.25 * lam[..., None, None] * v[..., :, None] * v[..., None, :]
    mean = p.means[rows, which]
    weights = p.weights.copy()
    weights[rows, which] *= 0.5
    means = p.means.copy()
    means[rows, which] = mean - delta
    covs = p.covs.copy()
    covs[rows, which] = half_cov
    return Params(np.concatenate([weights, 0.5 * p.weights[rows, which][:, None]], axis=1),
                  np.concatenate([means, (mean + delta)[:, None]], axis=1),
                  np.concatenate([covs, half_cov[:, None]], axis=1))


def _sample_split(phis: NDArray, zc: NDArray, w: NDArray, previous: Params,
                  which: NDArray[np.int64]) -> Params:
    """The samples of component which[b] (by the previous fit's responsibilities) split in
    two by the sign of their projection on its principal axis in joint coordinates zc
    ((N, C) or (B, N, C)); one M-step."""
    resp, _ = e_step(phis, previous)
    b = resp.shape[0]
    rows = np.arange(b)
    r = resp[rows, which] * w  # (B, N)
    total = r.sum(axis=1, keepdims=True) + 1e-300
    zb = zc if zc.ndim == 3 else zc[None]
    mean = np.einsum("bn,bnc->bc", r, np.broadcast_to(zb, (b, *zb.shape[1:]))) / total
    dev = zb - mean[:, None]  # (B, N, C)
    cov = np.einsum("bn,bnc,bnd->bcd", r, dev, dev) / total[..., None]
    axis = np.linalg.eigh(cov)[1][:, :, -1]  # (B, C)
    side = np.einsum("bnc,bc->bn", dev, axis) > 0
    new = resp[rows, which] * side
    out = resp.copy()
    out[rows, which] = resp[rows, which] * ~side
    n_frames, d = previous.means.shape[2:]
    return _from_resp(phis, w, np.concatenate([out, new[:, None]], axis=1), n_frames, d)


def _split_candidates(p: Params, n: int) -> list[NDArray[np.int64]]:
    """The components to split, per fit: largest weight x principal sd (mean over frames)."""
    lam = np.linalg.eigvalsh(p.covs)[..., -1].mean(axis=-1)  # (B, K)
    order = np.argsort(-(p.weights * np.sqrt(lam)), axis=1)
    return [order[:, j] for j in range(min(n, order.shape[1]))]


@dataclass(frozen=True)
class Data:
    """What a sweep fits: joint features phis ((N, J) or (B, N, J)), joint coordinates zc
    ((N, C) or (B, N, C); column 0 standardised time) for seeding and splits, P and D."""

    phis: NDArray[np.float64]
    zc: NDArray[np.float64]
    n_frames: int
    d: int
    starts: Starts

    def rows(self, idx: NDArray[np.int64]) -> Data:
        if self.phis.ndim == 2:
            return self
        return Data(self.phis[idx], self.zc[idx], self.n_frames, self.d, self.starts)


def fit_k(data: Data, w: NDArray, k: int, previous: Params | None,
          rngs: list[np.random.Generator], seeded: NDArray[np.bool_]) -> tuple[Params, NDArray]:
    """Best of the starts after SHORT_EM_ITER iterations each, then EM to convergence, for
    every fit of the batch: the time split, two splits of the K-1 fit and k-means++ (for the
    fits ``seeded``, or all with ``Starts.kmeans_all``). Returns parameters and (B,) ll."""
    b = w.shape[0]
    phis, zc, nf, d = data.phis, data.zc, data.n_frames, data.d
    z_time = zc[..., 0]
    time_start = _from_resp(phis, w, _one_hot(time_split_labels(z_time, w.shape, k), k), nf, d)
    if k == 1:
        return em(phis, w, time_start, EM_MAX_ITER)
    everyone = np.arange(b)
    starts, owners = [time_start], [everyone]
    if previous is not None:
        for which in _split_candidates(previous, 2):
            starts.append(_axis_split(previous, which) if data.starts.split == "axis"
                          else _sample_split(phis, zc, w, previous, which))
            owners.append(everyone)
    chosen = everyone if data.starts.kmeans_all else np.flatnonzero(seeded)
    if chosen.size:
        sub = data.rows(chosen)
        labels = kmeanspp_labels(sub.zc, w[chosen], k, [rngs[i] for i in chosen])
        starts.append(_from_resp(sub.phis, w[chosen], _one_hot(labels, k), nf, d))
        owners.append(chosen)
    owner = np.concatenate(owners)
    p, ll = em(_rows(phis, owner), w[owner], stack(starts), SHORT_EM_ITER)
    best = np.empty(b, dtype=np.int64)
    for i in range(b):
        mine = np.flatnonzero(owner == i)
        best[i] = mine[int(np.argmax(ll[mine]))]
    return em(phis, w, p.take(best), EM_MAX_ITER)


# -- the sweep over K, on one or two processes -------------------------------------------------
@dataclass
class _SweepState:
    """Where a sweep over K stopped: the last K's fits and each fit's generator."""

    k: int
    previous: Params | None
    rngs: list[np.random.Generator]


#: The data a sweep works on, set before its worker processes are forked (they inherit it).
_DATA: Data | None = None


def _single_threaded_blas():
    """BLAS limited to one thread: small algebra gains nothing from threads (on a busy
    machine their spinning makes EM many times slower)."""
    from threadpoolctl import threadpool_limits  # installed with scikit-learn

    return threadpool_limits(limits=1, user_api="blas")


def _sweep(args: tuple) -> tuple[list[tuple[Params, NDArray]], _SweepState]:
    """Fit K = state.k + 1 .. k_to for the fits ``rows`` of the batch (one process's share)."""
    rows, w, seeded, k_to, state = args
    assert _DATA is not None
    data = _DATA.rows(rows)
    out: list[tuple[Params, NDArray]] = []
    with _single_threaded_blas():
        for k in range(state.k + 1, k_to + 1):
            p, ll = fit_k(data, w, k, state.previous, state.rngs, seeded)
            out.append((p.copy(), ll))
            state = _SweepState(k, p, state.rngs)
    return out, state


def default_workers(w: NDArray, k_max: int, n_frames: int) -> int:
    """Two processes when there are two CPUs and the work is large enough to gain."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    return 2 if cpus >= 2 and w.size * k_max * n_frames > PARALLEL_WORK else 1


def sweep(data: Data, w: NDArray, seed: int, workers: int | None, k_stops: list[int],
          stop: Callable[[list[tuple[Params, NDArray]]], bool] | None = None,
          ) -> list[tuple[Params, NDArray]]:
    """Fits K = 1, 2, ... for the batch w (B, N) (row 0 the fit on all demonstrations), up
    to each K of ``k_stops`` in turn until ``stop(fits)`` says enough; returns per K the
    parameters and the mean log-likelihood (B,), split over ``workers`` processes (None:
    :func:`default_workers`)."""
    global _DATA
    b = w.shape[0]
    if workers is None:
        workers = default_workers(w, k_stops[-1], data.n_frames)
    workers = max(1, min(workers, b))
    groups = [np.arange(b)[j::workers] for j in range(workers)]
    states = [_SweepState(0, None, [np.random.default_rng(seed * 1009 + i) for i in g])
              for g in groups]
    seeded = [g == 0 for g in groups]
    order = np.argsort(np.concatenate(groups))
    fits: list[tuple[Params, NDArray]] = []
    _DATA = data
    # Workers that ignore the stop signals a process group gets, stopped with this process.
    many = interrupts.worker_pool(workers) if workers > 1 else contextlib.nullcontext()
    try:
        with many as pool:
            for k_to in k_stops:
                jobs = [(g, w[g], seeded[j], k_to, states[j]) for j, g in enumerate(groups)]
                results = pool.map(_sweep, jobs) if pool is not None else [_sweep(jobs[0])]
                states = [state for _, state in results]
                for i in range(len(results[0][0])):
                    fits.append((stack([res[i][0] for res, _ in results]).take(order),
                                 np.concatenate([res[i][1] for res, _ in results])[order]))
                if stop is not None and stop(fits):
                    break
    finally:
        _DATA = None
    return fits

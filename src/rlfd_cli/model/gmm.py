"""GMM over demonstration samples (paper eq. 2): EM with several starts, and the choice of K.

Samples are rows (t, x1, x2) in (s, m, m), each labelled with the demonstration it comes from.
EM runs on standardised columns and the parameters are returned in physical units.

The EM is our own, vectorised over a *batch* of fits that share the samples but weight them
differently: the fit on all demonstrations and the leave-one-demonstration-out fits (weight 0
on the held-out demonstration) run side by side, each from several starts. K grows from the
smallest candidate, and every K starts, among others, from the best K-1 fit with one component
split in two, which is why the training likelihood cannot fall as K grows.

K rules (``K_RULES``):

* ``cv`` (default): leave one demonstration out, fit on the rest, score the held-out one by
  its mean log conditional density log N(x | mu(t), Sigma(t)) per sample (eq. 3, what the
  controller uses; a per-sample mean, so it does not depend on the sampling rate). The
  smallest K that neither of the next two candidates beats by more than the standard error
  of the median of their per-fold gains (:func:`forward_median_rule`; docs/method.md
  compares it with the one-standard-error, paired and plain-maximum rules).
* ``bic``: the paper's plain argmin of BIC on the fit samples.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.model.conditioning import conditional_logpdf

#: Covariance floor added to the diagonal in standardised units (variance / column variance).
#: For a 0.1 m spread of positions this is (0.1 mm)^2: below a rehabilitation robot's encoder
#: resolution, so it never hides demonstrated variability, yet keeps every component invertible.
REG_COVAR = 1e-6

#: Default candidate K.
K_RANGE_DEFAULT = (1, 12)

#: The K rules: held-out demonstrations (default) or the paper's BIC argmin.
K_RULES = ("cv", "bic")
K_RULE_DEFAULT = "cv"

#: EM convergence: change of the mean log-likelihood per sample (nats) between iterations.
EM_TOL = 1e-4
EM_MAX_ITER = 300
#: Iterations every start runs before only the best start of each fit goes on ("short EM").
SHORT_EM_ITER = 8

#: The rules as stored in sessions and shown to users.
K_RULE_TEXT = {
    "cv": ("leave-one-demonstration-out: score = mean held-out log N(x | mu(t), Sigma(t)) "
           "per sample; the smallest K that neither of the next two K beats by more than the "
           "standard error of the median of their per-fold gains; candidates K = {lo}..{hi}, "
           "{n} folds, fit samples at {rate:g} Hz"),
    "bic": "BIC argmin over K = {lo}..{hi}, BIC on the fit samples ({rate:g} Hz)",
    "bic_single": ("BIC argmin over K = {lo}..{hi} (one demonstration: cross-validation "
                   "needs at least two), BIC on the fit samples ({rate:g} Hz)"),
}


@dataclass(frozen=True)
class GaussianMixture:
    """A fitted mixture: weights (K,), means (K, 3), covariances (K, 3, 3); columns (t, x1, x2)."""

    weights: NDArray[np.float64]
    means: NDArray[np.float64]
    covariances: NDArray[np.float64]

    @property
    def n_components(self) -> int:
        return int(self.weights.shape[0])


@dataclass(frozen=True)
class KSelection:
    """The candidate K, the BIC table, the K the rule picked and the rule in words.

    With the ``cv`` rule also: ``cv_score`` (n_k, n_folds) the held-out mean log density per
    sample (nats, positions in m) of each left-out demonstration, ``cv_mean`` and ``cv_se``
    (n_k,) its mean and standard error over the folds; ``coverage`` (n_k, n_folds) the share
    of the held-out demonstration's samples inside the 3-sigma ellipse of the model fitted
    without it. ``train_loglik`` (n_k,) the mean log-likelihood per fit sample (standardised
    units) of the fit on all demonstrations. ``rule_name`` is ``cv``, ``bic`` or ``fixed``.
    """

    k_values: NDArray[np.int64]
    bic: NDArray[np.float64]
    chosen: int
    rule: str
    rule_name: str = "bic"
    train_loglik: NDArray[np.float64] | None = None
    cv_score: NDArray[np.float64] | None = None
    cv_mean: NDArray[np.float64] | None = None
    cv_se: NDArray[np.float64] | None = None
    coverage: NDArray[np.float64] | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def top_of_range(self) -> bool:
        return self.k_values.shape[0] > 1 and self.chosen == int(self.k_values[-1])


# -- standardisation -----------------------------------------------------------------------
def _standardise(samples: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    centre = samples.mean(axis=0)
    scale = samples.std(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    return (samples - centre) / scale, centre, scale


def _to_physical(weights: NDArray, means: NDArray, covs: NDArray, centre: NDArray,
                 scale: NDArray) -> GaussianMixture:
    return GaussianMixture(weights=np.array(weights, dtype=float),
                           means=means * scale + centre,
                           covariances=covs * np.outer(scale, scale)[None])


# -- batched weighted EM ---------------------------------------------------------------------
@dataclass
class _Params:
    """B mixtures of K components: weights (B, K), means (B, K, D), covs (B, K, D, D)."""

    weights: NDArray[np.float64]
    means: NDArray[np.float64]
    covs: NDArray[np.float64]

    def take(self, idx: NDArray[np.int64]) -> _Params:
        return _Params(self.weights[idx], self.means[idx], self.covs[idx])


_PAIRS = [(i, j) for i in range(3) for j in range(i, 3)]  # the 6 products z_i z_j, i <= j


def _features(z: NDArray) -> NDArray:
    """[1, z_i, z_i z_j (i <= j)] (N, 10) of samples z (N, 3), or (B, N, 10) of one sample
    set per fit (B, N, 3): the sufficient statistics of a 3-D Gaussian. Both EM steps become
    one matrix product with them (BLAS), instead of (B, K, N, 3) algebra."""
    quad = np.stack([z[..., i] * z[..., j] for i, j in _PAIRS], axis=-1)
    return np.concatenate([np.ones((*z.shape[:-1], 1)), z, quad], axis=-1)


def _log_gauss(phi: NDArray, means: NDArray, covs: NDArray) -> NDArray:
    """log N(z_n | mean_bk, cov_bk) (B, K, N), with phi = _features(z).

    (z - m)^T P (z - m) = sum_ij P_ij z_i z_j - 2 z^T P m + m^T P m is linear in phi. In
    standardised units z = O(1), so even at the covariance floor (P ~ 1e6) the expansion loses
    no more than ~1e-9 of the distance.
    """
    b, k, d = means.shape
    chol = np.linalg.cholesky(covs)
    log_det = 2.0 * np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(-1)  # (B, K)
    prec = np.linalg.inv(covs)
    pm = np.einsum("bkij,bkj->bki", prec, means)
    coef = np.empty((b, k, 10))
    coef[..., 0] = np.einsum("bki,bki->bk", means, pm) + d * math.log(2.0 * math.pi) + log_det
    coef[..., 1:4] = -2.0 * pm
    for c, (i, j) in enumerate(_PAIRS):
        coef[..., 4 + c] = prec[..., i, j] * (1.0 if i == j else 2.0)
    if phi.ndim == 3:  # one sample set per fit
        return np.matmul(-0.5 * coef, np.swapaxes(phi, 1, 2))
    return ((-0.5 * coef.reshape(b * k, 10)) @ phi.T).reshape(b, k, phi.shape[0])


def _e_step(phi: NDArray, p: _Params) -> tuple[NDArray, NDArray]:
    """Responsibilities (B, K, N) and per-sample log-likelihood (B, N)."""
    with np.errstate(divide="ignore"):
        log_w = np.log(p.weights)
    lp = _log_gauss(phi, p.means, p.covs)
    lp += log_w[..., None]
    top = lp.max(axis=1, keepdims=True)
    lp -= top
    np.exp(lp, out=lp)
    total = lp.sum(axis=1, keepdims=True)
    lp /= total
    return lp, top[:, 0] + np.log(total[:, 0])


def _m_step(phi: NDArray, w: NDArray, resp: NDArray) -> _Params:
    """Weighted M-step: w (B, N) sample weights, resp (B, K, N) -> parameters."""
    b, k, n = resp.shape
    r = resp * w[:, None, :]
    stats = (np.matmul(r, phi) if phi.ndim == 3  # one sample set per fit
             else (r.reshape(b * k, n) @ phi).reshape(b, k, 10))
    nk = stats[..., 0] + 10 * np.finfo(float).eps  # (B, K)
    means = stats[..., 1:4] / nk[..., None]
    second = np.empty((b, k, 3, 3))
    for c, (i, j) in enumerate(_PAIRS):
        second[..., i, j] = second[..., j, i] = stats[..., 4 + c] / nk
    covs = second - means[..., :, None] * means[..., None, :] + REG_COVAR * np.eye(3)
    return _Params(nk / w.sum(axis=1)[:, None], means, covs)


def _mean_loglik(w: NDArray, lse: NDArray) -> NDArray:
    return (w * lse).sum(axis=1) / w.sum(axis=1)


def _em(phi: NDArray, w: NDArray, p: _Params, max_iter: int,
        tol: float = EM_TOL) -> tuple[_Params, NDArray]:
    """EM on every fit of the batch until each converges (or max_iter); returns the
    parameters and the mean log-likelihood per (weighted) sample (B,)."""
    b = w.shape[0]
    ll = np.full(b, -np.inf)
    active = np.arange(b)
    for _ in range(max_iter):
        sub = p.take(active)
        ph = phi if phi.ndim == 2 else phi[active]
        resp, lse = _e_step(ph, sub)
        new_ll = _mean_loglik(w[active], lse)
        done = np.abs(new_ll - ll[active]) < tol
        ll[active] = new_ll
        new = _m_step(ph, w[active], resp)
        p.weights[active], p.means[active], p.covs[active] = new.weights, new.means, new.covs
        active = active[~done]
        if active.size == 0:
            break
    # The likelihood of the returned parameters (one more E-step for the ones just updated).
    _, lse = _e_step(phi, p)
    return p, _mean_loglik(w, lse)


# -- starts ----------------------------------------------------------------------------------
def _from_labels(phi: NDArray, w: NDArray, labels: NDArray, k: int) -> _Params:
    """Parameters from hard labels (B, N) in 0..k-1 (one weighted M-step); an empty
    component falls back to all the data."""
    resp = (labels[:, None, :] == np.arange(k)[None, :, None]).astype(float)  # (B, K, N)
    empty = (resp * w[:, None, :]).sum(axis=2) < 4
    resp[empty] = 1.0
    p = _m_step(phi, w, resp)
    p.weights = np.where(empty, 1e-3, p.weights)
    p.weights /= p.weights.sum(axis=1, keepdims=True)
    return p


def _time_split_start(z: NDArray, w: NDArray, k: int) -> _Params:
    """K equal-duration time slices (time is column 0): the usual start for time-indexed LfD
    models, each component on its own stretch of the movement. z (N, 3) shared by the fits
    or (B, N, 3) one per fit."""
    def slots(t: NDArray) -> NDArray:
        edges = np.linspace(t.min(), t.max(), k + 1)
        return np.clip(np.searchsorted(edges, t, side="right") - 1, 0, k - 1)

    if z.ndim == 3:
        labels = np.stack([slots(zb[:, 0]) for zb in z])
    else:
        labels = np.broadcast_to(slots(z[:, 0]), w.shape)
    return _from_labels(_features(z), w, labels, k)


def _kmeanspp_start(z: NDArray, w: NDArray, k: int,
                    rngs: list[np.random.Generator]) -> _Params:
    """k-means++ seeding (D^2 sampling over each fit's samples, fit b drawing from rngs[b]),
    then nearest-centre labels."""
    return _from_labels(_features(z), w, kmeanspp_labels(z, w, k, rngs), k)


def kmeanspp_labels(z: NDArray, w: NDArray, k: int,
                    rngs: list[np.random.Generator]) -> NDArray[np.int64]:
    """The labels (B, N) of :func:`_kmeanspp_start` for samples z (N, D) of any dimension
    (also used by the task-parameterised EM, :mod:`rlfd_cli.model.tpgmm`), or (B, N, D) one
    sample set per fit."""
    b, n = w.shape
    labels = np.empty((b, n), dtype=np.int64)
    all_z = z
    for i in range(b):
        z = all_z if all_z.ndim == 2 else all_z[i]
        rng = rngs[i]
        prob = w[i] / w[i].sum()
        centres = [z[rng.choice(n, p=prob)]]
        d2 = ((z - centres[0]) ** 2).sum(axis=1)
        for _ in range(1, k):
            q = d2 * w[i]
            total = q.sum()
            centres.append(z[rng.choice(n, p=q / total if total > 0 else prob)])
            d2 = np.minimum(d2, ((z - centres[-1]) ** 2).sum(axis=1))
        c_arr = np.array(centres)
        labels[i] = ((z[:, None, :] - c_arr[None]) ** 2).sum(axis=2).argmin(axis=1)
    return labels


def _split_start(p: _Params, which: NDArray[np.int64]) -> _Params:
    """Grow K-1 -> K: component ``which[b]`` of fit b is replaced by two halves placed at
    +-0.5 sd along its principal axis, their variance along that axis shrunk by 3/4 (the two
    halves together keep the component's mean and covariance)."""
    b = p.weights.shape[0]
    rows = np.arange(b)
    cov = p.covs[rows, which]  # (B, D, D)
    vals, vecs = np.linalg.eigh(cov)
    lam, v = vals[:, -1], vecs[:, :, -1]  # principal axis (B,), (B, D)
    delta = 0.5 * np.sqrt(lam)[:, None] * v
    half_cov = cov - 0.25 * lam[:, None, None] * v[:, :, None] * v[:, None, :]
    mean = p.means[rows, which]
    weights = p.weights.copy()
    weights[rows, which] *= 0.5
    means = p.means.copy()
    means[rows, which] = mean - delta
    covs = p.covs.copy()
    covs[rows, which] = half_cov
    return _Params(np.concatenate([weights, 0.5 * p.weights[rows, which][:, None]], axis=1),
                   np.concatenate([means, (mean + delta)[:, None]], axis=1),
                   np.concatenate([covs, half_cov[:, None]], axis=1))


def _split_candidates(p: _Params, n: int) -> list[NDArray[np.int64]]:
    """The components to split, per fit: largest weight x principal sd first."""
    lam = np.linalg.eigvalsh(p.covs)[..., -1]
    order = np.argsort(-(p.weights * np.sqrt(lam)), axis=1)
    return [order[:, j] for j in range(min(n, order.shape[1]))]


def _stack(parts: list[_Params]) -> _Params:
    return _Params(np.concatenate([q.weights for q in parts]),
                   np.concatenate([q.means for q in parts]),
                   np.concatenate([q.covs for q in parts]))


def _fit_k(z: NDArray, w: NDArray, k: int, previous: _Params | None,
           rngs: list[np.random.Generator]) -> tuple[_Params, NDArray]:
    """Best of several starts for every fit of the batch: the time split, k-means++ and (from
    the K-1 fits) two splits. Every start runs SHORT_EM_ITER iterations; the best one of each
    fit goes on to convergence. Returns parameters and mean log-likelihood (B,)."""
    b = w.shape[0]
    phi = _features(z)
    if k == 1:
        return _em(phi, w, _time_split_start(z, w, 1), EM_MAX_ITER)
    starts = [_time_split_start(z, w, k), _kmeanspp_start(z, w, k, rngs)]
    if previous is not None:
        starts += [_split_start(previous, which) for which in _split_candidates(previous, 2)]
    n_starts = len(starts)
    tiled = phi if phi.ndim == 2 else np.concatenate([phi] * n_starts)
    p, ll = _em(tiled, np.tile(w, (n_starts, 1)), _stack(starts), SHORT_EM_ITER)
    best = ll.reshape(n_starts, b).argmax(axis=0) * b + np.arange(b)
    return _em(phi, w, p.take(best), EM_MAX_ITER)


def _fit_sweep(z: NDArray, w: NDArray, k_max: int,
               seeds: list[int]) -> list[tuple[_Params, NDArray]]:
    """Fit K = 1..k_max for every fit of the batch (weights w (B, N)), each K starting, among
    others, from the K-1 fit split. Fit b draws from default_rng(seeds[b]) only, so any split
    of the batch over processes gives the same result."""
    rngs = [np.random.default_rng(s) for s in seeds]
    out: list[tuple[_Params, NDArray]] = []
    previous: _Params | None = None
    for k in range(1, k_max + 1):
        p, ll = _fit_k(z, w, k, previous, rngs)
        out.append((_Params(p.weights.copy(), p.means.copy(), p.covs.copy()), ll))
        previous = p
    return out


def _worker(args: tuple) -> list[tuple[_Params, NDArray]]:
    z, w, k_max, seeds = args
    with _single_threaded_blas():
        return _fit_sweep(z, w, k_max, seeds)


def _single_threaded_blas():
    """A context limiting BLAS to one thread: 3x3 algebra gains nothing from threads, and on
    a busy machine their spinning makes EM many times slower."""
    from threadpoolctl import threadpool_limits  # installed with scikit-learn

    return threadpool_limits(limits=1, user_api="blas")


#: Above this many (fits x samples x max K) the folds are split over two processes.
PARALLEL_WORK = 150_000


def _run_batch(z: NDArray, w: NDArray, k_max: int, seed: int,
               workers: int | None) -> list[tuple[_Params, NDArray]]:
    """K = 1..k_max for all fits in w (B, N), on up to two processes (the fits are
    independent and each draws from its own generator, so the split changes nothing)."""
    b = w.shape[0]
    if workers is None:
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
        workers = 2 if cpus >= 2 and w.size * k_max > PARALLEL_WORK else 1
    workers = max(1, min(workers, b))
    seeds = [seed * 1009 + i for i in range(b)]
    if workers == 1:
        return _worker((z, w, k_max, seeds))
    import multiprocessing

    groups = [np.arange(b)[j::workers] for j in range(workers)]
    with multiprocessing.get_context("fork").Pool(workers) as pool:
        results = pool.map(_worker, [(z if z.ndim == 2 else z[g], w[g], k_max,
                                      [seeds[i] for i in g]) for g in groups])
    order = np.argsort(np.concatenate(groups))
    return [(_stack([res[j][0] for res in results]).take(order),
             np.concatenate([res[j][1] for res in results])[order]) for j in range(k_max)]


# -- scores ----------------------------------------------------------------------------------
def _conditional_logpdf(p: _Params, z: NDArray) -> tuple[NDArray, NDArray]:
    """log N(x | mu(t), Sigma(t)) (B, N) by GMR (eq. 3) on standardised samples z (N, D)
    (or (B, N, D), one set per fit), and the squared Mahalanobis distance (B, N) of x from
    mu(t) under Sigma(t): :func:`rlfd_cli.model.conditioning.conditional_logpdf`."""
    return conditional_logpdf(p.weights, p.means, p.covs, z)


def bic_value(mean_loglik: float, n: int, k: int, d: int = 3,
              n_params: int | None = None) -> float:
    """BIC = -2 log L + p log N with p = (K-1) + K D + K D (D+1) / 2 free parameters (or
    ``n_params`` when given, e.g. a task-parameterised model's count)."""
    p = (k - 1) + k * d + k * d * (d + 1) // 2 if n_params is None else int(n_params)
    return float(-2.0 * mean_loglik * n + p * math.log(n))


#: How many larger K the ``cv`` rule looks ahead before it stops.
LOOKAHEAD = 2


def forward_se_rule(k_values: NDArray, mean: NDArray, se: NDArray,
                    lookahead: int = LOOKAHEAD) -> int:
    """The one-standard-error rule, taken forward from the smallest candidate.

    K_j is chosen when none of the next ``lookahead`` candidates K_l raises the mean held-out
    score by more than its own standard error: mean_l - mean_j <= se_l for every l in
    j+1..j+lookahead (fewer at the top of the range). A larger K must thus predict held-out
    demonstrations better by more than the uncertainty of its own score to be preferred.
    Only the scores up to K + lookahead decide, so raising the top of the range does not
    change the answer, nor does raising its bottom to any value <= the answer. The top of the
    range is returned only when every step before it was a real improvement.
    """
    k_values = np.asarray(k_values)
    n = k_values.shape[0]
    for j in range(n):
        ahead = slice(j + 1, min(j + 1 + lookahead, n))
        if np.all(mean[ahead] - mean[j] <= se[ahead]):
            return int(k_values[j])
    return int(k_values[-1])


def forward_median_rule(k_values: NDArray, scores: NDArray,
                        lookahead: int = LOOKAHEAD) -> int:
    """The ``cv`` rule, paired and robust: K_j is chosen when none of the next ``lookahead``
    candidates K_l raises the held-out score of the typical fold by more than the noise of
    that median. With d_g = score(K_l, g) - score(K_j, g) the per-fold differences (scores
    (n_k, n_folds)): median(d) <= 1.2533 * 1.4826 MAD(d) / sqrt(n_folds) (the standard
    error of a median, from the median absolute deviation). Paired, because the folds'
    scores move together with K (their differences are far less noisy than the scores);
    median and MAD, because one demonstration unlike the others (its pace, a hesitation,
    its place) otherwise decides the mean and inflates the standard error of every K, which
    then stops at K = 2-4 (docs/method.md). As :func:`forward_se_rule`, only the scores up
    to K + lookahead decide, so the range above and any bottom <= the answer change nothing;
    the top of the range is returned only when every step before it was a real gain.

    With fewer than ``MEDIAN_MIN_FOLDS`` folds the median and MAD of so few differences are
    no estimate (the MAD of 3 numbers is one of them, and its SE formula is asymptotic), so
    the same paired comparison uses the mean gain against its standard error instead."""
    k_values = np.asarray(k_values)
    scores = np.asarray(scores, dtype=float)
    n = k_values.shape[0]
    for j in range(n):
        ahead = scores[j + 1: min(j + 1 + lookahead, n)] - scores[j]  # (<= lookahead, folds)
        gain, noise = paired_gain(ahead)
        if np.all(gain <= noise):
            return int(k_values[j])
    return int(k_values[-1])


#: Folds from which the median and MAD of per-fold gains are used (fewer: mean and SE).
MEDIAN_MIN_FOLDS = 5


def paired_gain(ahead: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """Typical gain and its noise for per-fold score differences ``ahead`` (m, folds):
    median and 1.2533 * 1.4826 MAD / sqrt(folds) from MEDIAN_MIN_FOLDS folds on, else mean
    and sample standard deviation / sqrt(folds); each (m,)."""
    folds = ahead.shape[1]
    if folds < MEDIAN_MIN_FOLDS:
        return ahead.mean(axis=1), ahead.std(axis=1, ddof=1) / math.sqrt(folds)
    median = np.median(ahead, axis=1)
    mad = np.median(np.abs(ahead - median[:, None]), axis=1)
    return median, 1.2533 * 1.4826 * mad / math.sqrt(folds)


#: 3-sigma band: squared Mahalanobis distance 9 in 2-D holds 1 - exp(-4.5) = 98.9% of a
#: Gaussian.
BAND_MAHA2 = 9.0


# -- the public entry points -----------------------------------------------------------------
def fit_gmm(samples: NDArray[np.float64], k: int, *, seed: int = 0) -> GaussianMixture:
    """EM fit (best of several starts) of a K-component full-covariance GMM to samples (N, 3)
    -> physical units."""
    z, centre, scale = _standardise(np.asarray(samples, dtype=float))
    p, _ = _run_batch(z, np.ones((1, z.shape[0])), int(k), seed, 1)[-1]
    return _to_physical(p.weights[0], p.means[0], p.covs[0], centre, scale)


def select_k(
    samples: NDArray[np.float64],
    k_values: NDArray[np.int64] | list[int],
    *,
    groups: NDArray[np.int64] | None = None,
    scored: NDArray[np.bool_] | None = None,
    rule: str = K_RULE_DEFAULT,
    seed: int = 0,
    rate_hz: float = 0.0,
    fixed: int | None = None,
    workers: int | None = None,
    fold_samples: list[NDArray[np.float64]] | None = None,
) -> tuple[GaussianMixture, KSelection]:
    """Fit every candidate K and pick one by ``rule`` (or take ``fixed``); return that fit
    and the table.

    samples (N, 3) rows (t, x1, x2) in s, m, m; groups (N,) the demonstration of each sample,
    the folds of the held-out scores (None: one demonstration, no held-out scores; the rule
    falls back to BIC); scored (N,) which samples the held-out scores and coverage count
    (default all; padding rows are fitted but not scored). With two or more demonstrations
    the held-out scores and coverage are computed whatever the rule. fold_samples: for the
    fold of each demonstration (in the order of its group label), the samples (N, 3) as that
    fold sees them (times aligned without the held-out demonstration; rows as in
    ``samples``), fitted and scored instead of ``samples`` in that fold.
    """
    if rule not in K_RULES:
        raise ValueError(f"unknown K rule {rule!r}")
    x = np.asarray(samples, dtype=float)
    z, centre, scale = _standardise(x)
    n = z.shape[0]
    if fixed is not None:
        k_values = np.array([int(fixed)], dtype=np.int64)
    k_values = np.asarray(sorted(set(int(k) for k in k_values)), dtype=np.int64)
    labels = np.zeros(n, dtype=np.int64) if groups is None else np.asarray(groups)
    score_mask = np.ones(n, dtype=bool) if scored is None else np.asarray(scored, dtype=bool)
    _, folds_of = np.unique(labels, return_inverse=True)
    n_groups = int(folds_of.max()) + 1
    with_cv = n_groups >= 2
    weights = [np.ones(n)]
    if with_cv:
        weights += [(folds_of != g).astype(float) for g in range(n_groups)]
    fit_z = z
    if with_cv and fold_samples is not None:
        if len(fold_samples) != n_groups:
            raise ValueError(f"{len(fold_samples)} fold sample sets for {n_groups} folds")
        fit_z = np.stack([z] + [(np.asarray(f, dtype=float) - centre) / scale
                                for f in fold_samples])
    every_k = _run_batch(fit_z, np.array(weights), int(k_values[-1]), seed, workers)
    fits = [every_k[int(k) - 1] for k in k_values]
    train_ll = np.array([ll[0] for _, ll in fits])
    bic = np.array([bic_value(float(ll[0]), n, int(k))
                    for (_, ll), k in zip(fits, k_values, strict=True)])
    lo, hi = int(k_values[0]), int(k_values[-1])
    out_warnings: list[str] = []
    cv_score = cv_mean = cv_se = coverage = None
    if with_cv:
        log_area = float(np.log(scale[1:]).sum())  # densities per m^2, not per standard unit
        cv_score = np.empty((len(k_values), n_groups))
        coverage = np.empty((len(k_values), n_groups))
        for j, (p, _) in enumerate(fits):
            logpdf, maha = _conditional_logpdf(p.take(np.arange(1, n_groups + 1)),
                                               z if fit_z.ndim == 2 else fit_z[1:])
            for g in range(n_groups):
                mine = (folds_of == g) & score_mask
                cv_score[j, g] = logpdf[g, mine].mean() - log_area
                coverage[j, g] = float(np.mean(maha[g, mine] <= BAND_MAHA2))
        cv_mean = cv_score.mean(axis=1)
        cv_se = cv_score.std(axis=1, ddof=1) / math.sqrt(n_groups)
    if fixed is not None:
        chosen, name, text = int(fixed), "fixed", f"fixed by --k {int(fixed)}"
    elif rule == "cv" and with_cv:
        assert cv_score is not None  # scored whenever with_cv
        chosen = forward_median_rule(k_values, cv_score)
        name = "cv"
        text = K_RULE_TEXT["cv"].format(lo=lo, hi=hi, n=n_groups, rate=rate_hz)
    else:
        chosen = int(k_values[int(np.argmin(bic))])
        name = "bic"
        text = K_RULE_TEXT["bic" if rule == "bic" else "bic_single"].format(lo=lo, hi=hi,
                                                                            rate=rate_hz)
        if rule == "cv":
            out_warnings.append("one demonstration: K chosen by BIC instead of held-out "
                                "demonstrations (cross-validation needs at least two)")
    j = int(np.flatnonzero(k_values == chosen)[0])
    p = fits[j][0]
    gmm = _to_physical(p.weights[0], p.means[0], p.covs[0], centre, scale)
    selection = KSelection(k_values, bic, chosen, text, name, train_ll, cv_score, cv_mean,
                           cv_se, coverage, out_warnings)
    if name != "fixed" and selection.top_of_range:
        out_warnings.append(
            f"K = {chosen} is the top of the candidate range {lo}..{hi}: larger K kept "
            "predicting held-out demonstrations better; the range may be too small "
            "(widen --k-range)" if name == "cv" else
            f"K = {chosen} is the top of the candidate range {lo}..{hi} (BIC still falling);"
            " the range may be too small (widen --k-range)")
    return gmm, selection

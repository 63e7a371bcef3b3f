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
  compares it with the one-standard-error, paired and plain-maximum rules). A choice at the
  top of the range is tested by fitting the next two K (:func:`beyond_top`): that decides
  whether ``fit`` warns, never the choice.
* ``bic``: the paper's plain argmin of BIC on the fit samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.bounds import KRule
from rlfd_cli.model import em
from rlfd_cli.model.conditioning import conditional_logpdf
from rlfd_cli.model.em import EM_MAX_ITER as EM_MAX_ITER  # re-exported: the plain fit's EM
from rlfd_cli.model.em import EM_TOL as EM_TOL
from rlfd_cli.model.em import PARALLEL_WORK as PARALLEL_WORK
from rlfd_cli.model.em import REG_COVAR as REG_COVAR
from rlfd_cli.model.em import SHORT_EM_ITER as SHORT_EM_ITER

#: Default candidate K.
K_RANGE_DEFAULT = (1, 12)

#: The K rules (:class:`rlfd_cli.bounds.KRule`): held-out demonstrations (default) or the
#: paper's BIC argmin.
K_RULES: tuple[str, ...] = tuple(rule.value for rule in KRule)
K_RULE_DEFAULT: str = KRule.CV.value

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


# -- the plain model on the one EM engine (one identity frame) ---------------------------------
#: The plain model's starts: its components split along their own principal axis, k-means++
#: for every fit of the batch.
PLAIN_STARTS = em.Starts(split="axis", kmeans_all=True)


def plain_data(z: NDArray) -> em.Data:
    """Standardised samples (N, 3) shared by the fits, or (B, N, 3) one set per fit, as the
    engine's one-frame data."""
    zf = z[..., None, :, :]  # (..., P = 1, N, D)
    return em.Data(em.joint_features(zf), z, 1, z.shape[-1], PLAIN_STARTS)


def _run_batch(z: NDArray, w: NDArray, k_max: int, seed: int,
               workers: int | None) -> list[tuple[em.Params, NDArray]]:
    """K = 1..k_max for all fits in w (B, N), on up to two processes (the fits are
    independent and each draws from its own generator, so the split changes nothing)."""
    return em.sweep(plain_data(z), w, seed, workers, [int(k_max)])


def _conditional_logpdf(p: em.Params, z: NDArray) -> tuple[NDArray, NDArray]:
    """log N(x | mu(t), Sigma(t)) (B, N) by GMR (eq. 3) of a one-frame batch on standardised
    samples z (N, D) (or (B, N, D), one set per fit), and the squared Mahalanobis distance
    (B, N): :func:`rlfd_cli.model.conditioning.conditional_logpdf`."""
    return conditional_logpdf(p.weights, p.means[:, :, 0], p.covs[:, :, 0], z)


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


def choose(k_values: NDArray[np.int64], bic: NDArray, train_ll: NDArray,
           cv_score: NDArray | None, coverage: NDArray | None, *, rule: str,
           fixed: int | None, n_groups: int, rate_hz: float, hi: int | None = None,
           prefix: str = "", stopped: bool = False,
           beyond: NDArray | None = None) -> KSelection:
    """The K a rule picks from the scores of the candidates ``k_values`` (n_k,), with the
    rule in words and the warnings: ``fixed`` if given, else ``cv`` on the held-out scores
    (n_k, n_groups) when there are two or more demonstrations, else the BIC argmin. ``hi``
    the top of the requested range (default the last candidate; larger when a sweep
    ``stopped`` early because larger K could not change the choice); ``prefix`` starts the
    rule's text (the model kind). ``beyond`` (m, n_groups): the held-out scores of K = hi+1
    .. hi+m, fitted only to test a ``cv`` choice at the top (:func:`beyond_top`)."""
    lo, last = int(k_values[0]), int(k_values[-1])
    hi = last if hi is None else int(hi)
    with_cv = cv_score is not None
    out_warnings: list[str] = []
    cv_mean = cv_se = None
    if with_cv:
        assert cv_score is not None
        cv_mean = cv_score.mean(axis=1)
        cv_se = cv_score.std(axis=1, ddof=1) / math.sqrt(n_groups)
    if fixed is not None:
        chosen, name, text = int(fixed), "fixed", f"fixed by --k {int(fixed)}"
    elif rule == "cv" and cv_score is not None:
        chosen = forward_median_rule(k_values, cv_score)
        name = "cv"
        text = prefix + K_RULE_TEXT["cv"].format(lo=lo, hi=hi, n=n_groups, rate=rate_hz)
        if stopped:
            text += f" (fitted up to K = {last}: larger K cannot change the choice)"
    else:
        chosen = int(k_values[int(np.argmin(bic))])
        name = "bic"
        text = prefix + K_RULE_TEXT["bic" if rule == "bic" else "bic_single"].format(
            lo=lo, hi=hi, rate=rate_hz)
        if rule == "cv":
            out_warnings.append("one demonstration: K chosen by BIC instead of held-out "
                                "demonstrations (cross-validation needs at least two)")
    at_top = (name != "fixed" and not stopped and k_values.shape[0] > 1
              and chosen == last)
    if at_top and name == "cv" and beyond is not None and cv_score is not None:
        gain, noise, better = beyond_top(cv_score[-1], beyond)
        if better is None:
            text += (f"; at the top, K = {last + 1}..{last + beyond.shape[0]} were fitted too "
                     f"and neither beats K = {last}")
        else:
            out_warnings.append(
                f"K = {chosen} is the top of the candidate range {lo}..{hi}: K = "
                f"{last + 1 + better} predicts held-out demonstrations better still "
                f"({gain:+.2f} nats per sample for the typical fold, noise {noise:.2f}); the "
                "range may be too small (widen --k-range)")
    elif at_top:
        out_warnings.append(
            f"K = {chosen} is the top of the candidate range {lo}..{hi}: larger K kept "
            "predicting held-out demonstrations better; the range may be too small "
            "(widen --k-range)" if name == "cv" else
            f"K = {chosen} is the top of the candidate range {lo}..{hi} (BIC still falling);"
            " the range may be too small (widen --k-range)")
    return KSelection(k_values, bic, chosen, text, name, train_ll, cv_score, cv_mean, cv_se,
                      coverage, out_warnings)


def beyond_top(top: NDArray, beyond: NDArray) -> tuple[float, float, int | None]:
    """Whether a ``cv`` choice at the top of the range is a real stop, by the rule's own test
    (:func:`paired_gain`, as :func:`forward_median_rule`): the held-out scores ``beyond``
    (m, folds) of the next m K against ``top`` (folds,), the top's. Returns the typical gain
    and its noise of the first K that beats the top (or of the largest gain when none does)
    and that K's index in ``beyond`` (None: none beats it, so a range reaching K + m would
    choose the same K)."""
    gain, noise = paired_gain(np.asarray(beyond, dtype=float) - np.asarray(top)[None])
    beats = np.flatnonzero(gain > noise)
    j = int(beats[0]) if beats.size else int(np.argmax(gain))
    return float(gain[j]), float(noise[j]), (int(beats[0]) if beats.size else None)


# -- the public entry points -----------------------------------------------------------------
def fit_gmm(samples: NDArray[np.float64], k: int, *, seed: int = 0) -> GaussianMixture:
    """EM fit (best of several starts) of a K-component full-covariance GMM to samples (N, 3)
    -> physical units."""
    z, centre, scale = _standardise(np.asarray(samples, dtype=float))
    p, _ = _run_batch(z, np.ones((1, z.shape[0])), int(k), seed, 1)[-1]
    return _to_physical(p.weights[0], p.means[0, :, 0], p.covs[0, :, 0], centre, scale)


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
    log_area = float(np.log(scale[1:]).sum())  # densities per m^2, not per standard unit
    held_z = z if fit_z.ndim == 2 else fit_z[1:]
    mine = [(folds_of == g) & score_mask for g in range(n_groups)]
    rows: dict[int, tuple[NDArray, NDArray]] = {}  # K -> held-out score, coverage (folds,)

    def held_out(k: int, p: em.Params) -> tuple[NDArray, NDArray]:
        if k not in rows:
            logpdf, maha = _conditional_logpdf(p.take(np.arange(1, n_groups + 1)), held_z)
            rows[k] = (np.array([logpdf[g, m].mean() - log_area for g, m in enumerate(mine)]),
                       np.array([float(np.mean(maha[g, m] <= BAND_MAHA2))
                                 for g, m in enumerate(mine)]))
        return rows[k]

    top = int(k_values[-1])
    # A cv choice at the top of the range is tested by fitting K = top+1 .. top+LOOKAHEAD
    # (the rule's own look-ahead), only then: that decides the warning, never the choice.
    look_past = with_cv and fixed is None and rule == "cv"

    def below_top(fits: list[tuple[em.Params, NDArray]]) -> bool:
        cv = np.array([held_out(int(k), fits[int(k) - 1][0])[0] for k in k_values])
        return forward_median_rule(k_values, cv) < top

    every_k = em.sweep(plain_data(fit_z), np.array(weights), seed, workers,
                       [top, top + LOOKAHEAD] if look_past else [top],
                       below_top if look_past else None)
    fits = [every_k[int(k) - 1] for k in k_values]
    train_ll = np.array([ll[0] for _, ll in fits])
    bic = np.array([bic_value(float(ll[0]), n, int(k))
                    for (_, ll), k in zip(fits, k_values, strict=True)])
    cv_score = coverage = beyond = None
    if with_cv:
        table = [held_out(int(k), p) for (p, _), k in zip(fits, k_values, strict=True)]
        cv_score = np.array([score for score, _ in table])
        coverage = np.array([cover for _, cover in table])
        if len(every_k) > top:
            beyond = np.array([held_out(k, every_k[k - 1][0])[0]
                               for k in range(top + 1, len(every_k) + 1)])
    selection = choose(k_values, bic, train_ll, cv_score, coverage, rule=rule, fixed=fixed,
                       n_groups=n_groups, rate_hz=rate_hz, beyond=beyond)
    chosen = selection.chosen
    j = int(np.flatnonzero(k_values == chosen)[0])
    p = fits[j][0]
    gmm = _to_physical(p.weights[0], p.means[0, :, 0], p.covs[0, :, 0], centre, scale)
    return gmm, selection

"""GMM fit (paper eq. 2) and the choice of K: EM against independent computations, the
held-out score against GMR + scipy, the K rules on i.i.d. data from known mixtures and on
hand-made score tables."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from rlfd_cli.model import em
from rlfd_cli.model import gmm as gm
from rlfd_cli.model.gmm import EM_TOL, fit_gmm, forward_median_rule, forward_se_rule, select_k
from rlfd_cli.model.gmr import gmr

K_RANGE = list(range(1, 9))
SEEDS = list(range(10))


def true_mixture(k: int, seed: int, n_per: int = 120):
    """k well-separated 3-D Gaussians (centres >= 7 apart, each sd < 1.2), i.i.d. samples,
    equal weights. Columns are (t, x1, x2) in arbitrary units; scales differ per column."""
    centres = {
        3: np.array([[0, 0, 0], [5, 5, 0], [10, 0, 5]], float),
        5: np.array([[0, 0, 0], [5, 5, 0], [10, 0, 5], [15, 5, 5], [20, 0, 0]], float),
    }[k]
    rng = np.random.default_rng(seed)
    covs = []
    for _ in range(k):
        a = rng.normal(size=(3, 3)) * 0.3
        covs.append(a @ a.T + 0.2 * np.eye(3))
    x = np.vstack([rng.multivariate_normal(m, c, size=n_per) for m, c in zip(centres, covs,
                                                                            strict=True)])
    rng.shuffle(x)
    return x, centres, np.stack(covs)


def random_groups(n: int, seed: int, n_groups: int = 5) -> np.ndarray:
    """i.i.d. samples dealt into n_groups 'demonstrations' (the folds)."""
    return np.random.default_rng(1000 + seed).permutation(np.arange(n) % n_groups)


@cache
def selection(k: int, seed: int, rule: str = "cv"):
    """select_k over K = 1..8 on true_mixture(k, seed) (cached: shared by several tests)."""
    x, _, _ = true_mixture(k, seed)
    return select_k(x, K_RANGE, groups=random_groups(len(x), seed), rule=rule, seed=0)


def matched(fitted_means: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Index of the fitted component nearest to each true centre (must be a permutation)."""
    d = np.linalg.norm(fitted_means[None] - centres[:, None], axis=2)
    order = d.argmin(axis=1)
    assert sorted(order.tolist()) == list(range(len(centres)))
    return order


def mixture_loglik(x: np.ndarray, gmm) -> np.ndarray:
    """log f(x) (N,) of eq. 2 with scipy's normal densities (independent of rlfd's EM)."""
    dens = sum(w * multivariate_normal(m, c).pdf(x)
               for w, m, c in zip(gmm.weights, gmm.means, gmm.covariances, strict=True))
    return np.log(dens)


# -- the K rules on i.i.d. data from known mixtures ---------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("k", [3, 5])
def test_cv_rule_finds_the_true_k_in_at_least_9_of_10_seeds(k):
    chosen = [selection(k, seed)[1].chosen for seed in SEEDS]
    assert sum(c == k for c in chosen) >= 9, chosen


@pytest.mark.parametrize("seed", SEEDS[:3])
def test_bic_rule_is_the_argmin_and_finds_the_true_k(seed):
    _, sel = selection(5, seed, "bic")
    assert sel.rule_name == "bic"
    assert sel.chosen == int(sel.k_values[np.argmin(sel.bic)]) == 5


@pytest.mark.parametrize("seed", SEEDS[:5])
def test_fit_recovers_the_true_parameters_in_physical_units(seed):
    _, centres, covs = true_mixture(3, seed)
    gmm, _ = selection(3, seed)
    assert gmm.n_components == 3
    order = matched(gmm.means, centres)
    np.testing.assert_allclose(gmm.means[order], centres, atol=0.25)
    np.testing.assert_allclose(gmm.weights[order], 1 / 3, atol=0.02)
    np.testing.assert_allclose(gmm.covariances[order], covs, atol=0.2)
    np.testing.assert_allclose(gmm.weights.sum(), 1.0, rtol=1e-12)


# -- EM: its likelihood, checked independently, and that it does not fall with K ----------
@pytest.mark.parametrize("k,seed", [(3, 0), (5, 1), (5, 2)])
def test_training_loglik_is_what_scipy_computes_and_never_falls_with_k(k, seed):
    x, _, _ = true_mixture(k, seed)
    gmm, sel = selection(k, seed)
    # The stored per-sample log-likelihood is in standardised units: physical = minus the
    # log of the column scales.
    scale = x.std(axis=0)
    j = int(np.flatnonzero(sel.k_values == sel.chosen)[0])
    np.testing.assert_allclose(mixture_loglik(x, gmm).mean(),
                               sel.train_loglik[j] - np.log(scale).sum(), rtol=0, atol=1e-9)
    assert np.all(np.diff(sel.train_loglik) >= -EM_TOL), sel.train_loglik


@pytest.mark.slow
def test_em_matches_or_beats_scikit_learn_best_of_ten_starts():
    from sklearn.mixture import GaussianMixture
    from threadpoolctl import threadpool_limits

    x, _, _ = true_mixture(5, 3)
    z = (x - x.mean(0)) / x.std(0)
    for k in (2, 5, 7):
        ours = mixture_loglik(x, fit_gmm(x, k)).mean()
        with threadpool_limits(1):
            sk = GaussianMixture(k, covariance_type="full", reg_covar=1e-6, n_init=10,
                                 random_state=0, tol=1e-5, max_iter=500).fit(z)
        theirs = sk.score(z) - np.log(x.std(0)).sum()
        assert ours >= theirs - 1e-3, (k, ours, theirs)


def test_single_component_fit_is_sample_mean_and_covariance():
    rng = np.random.default_rng(5)
    x = rng.normal(size=(400, 3)) @ np.array([[0.5, 0, 0], [0.1, 0.01, 0], [0, 0.002, 0.03]])
    x += [2.0, 0.1, -0.2]
    gmm = fit_gmm(x, 1)
    np.testing.assert_allclose(gmm.weights, [1.0])
    np.testing.assert_allclose(gmm.means[0], x.mean(axis=0), rtol=1e-10, atol=1e-12)
    # ML covariance (divisor N) plus the documented 1e-6 floor in standardised units.
    cov = np.cov(x, rowvar=False, bias=True) + 1e-6 * np.diag(x.var(axis=0))
    np.testing.assert_allclose(gmm.covariances[0], cov, rtol=1e-8, atol=1e-14)


def test_weighted_m_step_equals_the_m_step_on_the_subset():
    rng = np.random.default_rng(2)
    z = rng.normal(size=(200, 3))
    keep = rng.random(200) < 0.6
    resp = rng.random((1, 3, 200))
    resp /= resp.sum(axis=1, keepdims=True)
    def m_step(samples, w, r):  # the engine's M-step with one identity frame
        p = em.m_step(em.joint_features(samples[None]), r * w[:, None, :], w.sum(axis=1), 1, 3)
        return em.Params(p.weights, p.means[:, :, 0], p.covs[:, :, 0])

    weighted = m_step(z, keep[None].astype(float), resp)
    subset = m_step(z[keep], np.ones((1, keep.sum())), resp[:, :, keep])
    for a, b in ((weighted.weights, subset.weights), (weighted.means, subset.means),
                 (weighted.covs, subset.covs)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
    # ... and the covariance is the weighted one computed directly.
    r = resp[0, 1, keep]
    m = (r[:, None] * z[keep]).sum(0) / r.sum()
    d = z[keep] - m
    np.testing.assert_allclose(weighted.covs[0, 1],
                               (r[:, None, None] * d[:, :, None] * d[:, None, :]).sum(0) / r.sum()
                               + 1e-6 * np.eye(3), rtol=1e-10)


def test_fitted_parameters_follow_the_units_of_the_data():
    # Same data in other units (x in mm instead of m, t shifted): standardisation must make the
    # fitted parameters transform exactly like the data.
    x, _, _ = true_mixture(3, 7)
    scale = np.array([1.0, 1000.0, 1000.0])
    shift = np.array([30.0, -5.0, 2.0])
    a = fit_gmm(x, 3)
    b = fit_gmm(x * scale + shift, 3)
    order = matched(b.means, a.means * scale + shift)
    np.testing.assert_allclose(b.means[order], a.means * scale + shift, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(b.covariances[order], a.covariances * np.outer(scale, scale),
                               rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(b.weights[order], a.weights, atol=1e-8)


# -- the held-out score and coverage, against GMR (eq. 3) and scipy -----------------------
def test_heldout_score_and_coverage_match_gmr_and_scipy():
    x, _, _ = true_mixture(3, 4)
    groups = random_groups(len(x), 4, 3)
    _, sel = select_k(x, [2, 3], groups=groups, seed=0)
    for j, k in enumerate(sel.k_values):
        for g in range(3):
            fold = fit_gmm(x[groups != g], int(k))  # not the same starts: compare loosely
            held = x[groups == g]
            mu, sigma = gmr(fold.weights, fold.means, fold.covariances, held[:, 0])
            logpdf = np.array([multivariate_normal(m, s).logpdf(p)
                               for m, s, p in zip(mu, sigma, held[:, 1:], strict=True)])
            d = held[:, 1:] - mu
            maha = np.einsum("nd,nde,ne->n", d, np.linalg.inv(sigma), d)
            assert sel.cv_score[j, g] == pytest.approx(logpdf.mean(), abs=0.05)
            assert sel.coverage[j, g] == pytest.approx(np.mean(maha <= 9.0), abs=0.03)
    np.testing.assert_allclose(sel.cv_mean, sel.cv_score.mean(axis=1))
    np.testing.assert_allclose(sel.cv_se, sel.cv_score.std(axis=1, ddof=1) / np.sqrt(3))


def test_conditional_logpdf_is_exact_for_given_parameters():
    # For fixed parameters the score is exactly GMR + a 2-D normal density.
    x, _, _ = true_mixture(3, 1)
    gmm = fit_gmm(x, 3)
    z, centre, scale = gm._standardise(x)
    p = em.Params(gmm.weights[None], ((gmm.means - centre) / scale)[None, :, None],
                  (gmm.covariances / np.outer(scale, scale))[None, :, None])
    logpdf, _ = gm._conditional_logpdf(p, z)
    mu, sigma = gmr(gmm.weights, gmm.means, gmm.covariances, x[:, 0])
    expected = [multivariate_normal(m, s).logpdf(q) for m, s, q in zip(mu, sigma, x[:, 1:],
                                                                      strict=True)]
    np.testing.assert_allclose(logpdf[0] - np.log(scale[1:]).sum(), expected, rtol=1e-9,
                               atol=1e-9)


# -- the fit itself: deterministic, same on one or two processes, fallbacks ---------------
def test_select_k_is_deterministic_sorts_candidates_and_does_not_depend_on_workers():
    x, _, _ = true_mixture(3, 2, n_per=60)
    groups = random_groups(len(x), 2)
    g1, s1 = select_k(x, [4, 2, 3, 1, 3], groups=groups, workers=1)
    g2, s2 = select_k(x, [1, 2, 3, 4], groups=groups, workers=2)
    np.testing.assert_array_equal(s1.k_values, [1, 2, 3, 4])
    # (BLAS sums in another order for another batch size: equal to rounding)
    np.testing.assert_allclose(s1.bic, s2.bic, rtol=1e-12)
    np.testing.assert_allclose(s1.cv_score, s2.cv_score, rtol=1e-12)
    np.testing.assert_allclose(g1.means, g2.means, rtol=1e-10)
    assert s1.chosen == s2.chosen
    assert "1..4" in s1.rule


def test_one_demonstration_falls_back_to_bic_and_says_so():
    x, _, _ = true_mixture(3, 0)
    _, sel = select_k(x, K_RANGE, groups=np.zeros(len(x), dtype=int))
    assert sel.rule_name == "bic" and sel.cv_score is None and sel.coverage is None
    assert sel.chosen == int(sel.k_values[np.argmin(sel.bic)])
    assert any("one demonstration" in w for w in sel.warnings)
    assert "cross-validation needs at least two" in sel.rule


def test_fixed_k_keeps_heldout_scores():
    x, _, _ = true_mixture(3, 0)
    gmm, sel = select_k(x, K_RANGE, groups=random_groups(len(x), 0), fixed=2)
    assert gmm.n_components == 2 and sel.rule_name == "fixed"
    assert sel.cv_score.shape == (1, 5) and sel.coverage.shape == (1, 5)
    assert sel.warnings == []


def test_bic_value_counts_the_free_parameters():
    # K = 2 in 3-D: 1 weight + 6 mean + 12 covariance entries = 19 parameters.
    assert gm.bic_value(-1.5, 100, 2) == pytest.approx(300.0 + 19 * np.log(100))


# -- forward_se_rule on hand-made score tables --------------------------------------------
@pytest.mark.parametrize("mean,se,expected", [
    ([1.0, 5.0, 5.1, 5.15], [0.2] * 4, 2),          # gains after K=2 below their SE
    ([1.0, 5.0, 5.1, 6.0], [0.2] * 4, 4),           # K+2 beats K=2 by 1.0 > SE: go on
    ([1.0, 2.0, 3.0, 4.0], [0.2] * 4, 4),           # always better: the top (then warn)
    ([5.0, 4.0, 3.0], [0.1] * 3, 1),                # worse with K: the simplest
    ([1.0, 1.05, 3.0, 3.01, 3.0], [0.1] * 5, 3),    # a plateau at K=2 is looked past
    ([1.0, 1.5, 1.55], [0.01, 0.6, 0.6], 1),        # the larger K's own SE decides
    ([2.0], [0.1], 1),
])
def test_forward_se_rule_tables(mean, se, expected):
    k_values = np.arange(1, len(mean) + 1)
    assert forward_se_rule(k_values, np.array(mean), np.array(se)) == expected


def test_forward_se_rule_does_not_depend_on_the_range_around_its_answer():
    mean = np.array([1.0, 3.0, 4.0, 4.05, 4.1, 4.12, 4.3, 4.2, 4.25, 4.2])
    se = np.full(mean.shape, 0.15)
    k = np.arange(1, 11)
    answers = {forward_se_rule(k[lo:hi], mean[lo:hi], se[lo:hi])
               for lo in range(0, 3) for hi in range(6, 11)}
    assert answers == {3}
    assert forward_se_rule(np.array([3, 4, 5, 6]), mean[2:6], se[2:6]) == 3  # values, not index


@pytest.mark.parametrize("medians,expected", [
    ([1.0, 2.0, 3.0, 2.5, 2.0], 3),   # rises to K = 3, the next two do not raise it
    ([1.0, 0.5, 0.4], 1),             # falls at once
    ([1.0, 0.9, 1.5, 1.4, 1.3], 3),   # a dip at K = 2 is looked past
    ([1.0, 2.0, 3.0], 3),             # top of the range only when every step rose
])
def test_forward_median_rule_tables(medians, expected):
    """The median over folds decides: each table's folds are (m - 5, m, m, m, m + 100)."""
    scores = np.array([[m - 5.0, m, m, m, m + 100.0] for m in medians])
    assert forward_median_rule(np.arange(1, len(medians) + 1), scores) == expected


def test_forward_median_rule_with_three_folds_uses_the_mean_gain_and_its_se():
    """Three folds, by hand: K1 -> K2 gains (1, 1.2, 0.8), mean 1.0 against SE 0.2/sqrt(3) =
    0.115: a real gain. K2 -> K3 gains (0.05, 0.1, -0.1), mean 0.017 against SE 0.060, and
    K2 -> K4 gains (-0.1, 0.05, 0), mean -0.017: neither beats K2, so K = 2."""
    scores = np.array([[0.0, 0.0, 0.0], [1.0, 1.2, 0.8], [1.05, 1.3, 0.7], [0.9, 1.25, 0.8]])
    assert forward_median_rule(np.arange(1, 5), scores) == 2
    # and K3 -> K4 gains of (0.1, 0.1, 0.1) + K3 as the typical fold: a zero-spread real gain
    rising = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [1.5, 1.6, 1.4], [2.0, 2.1, 1.9]])
    assert forward_median_rule(np.arange(1, 5), rising) == 4


def test_forward_median_rule_ignores_one_odd_fold():
    """One fold that falls with K (a demonstration unlike the others) does not stop the rule,
    where the one-standard-error rule on the mean stops at K = 1."""
    k = np.arange(1, 7)
    typical = np.array([1.0, 2.0, 3.0, 3.5, 3.4, 3.3])
    scores = np.column_stack([typical, typical + 0.1, typical - 0.1, typical + 0.05,
                              10.0 - 4.0 * k])
    assert forward_median_rule(k, scores) == 4
    se = scores.std(axis=1, ddof=1) / np.sqrt(5)
    assert forward_se_rule(k, scores.mean(axis=1), se) == 1

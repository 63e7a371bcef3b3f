"""The one batched conditioning (model/conditioning.py) against independent computations.

A batch of B mixtures, each with its own query times and positions (what the held-out score
does), must equal B separate single-mixture evaluations written out here with the textbook
per-component formulas and scipy's normal density; any D.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from rlfd_cli.model.conditioning import Conditioner, conditional_logpdf


def mixture(rng: np.random.Generator, k: int, d: int):
    roots = rng.normal(size=(k, 1 + d, 1 + d)) * 0.3
    covs = roots @ np.swapaxes(roots, 1, 2) + 0.05 * np.eye(1 + d)
    means = rng.normal(size=(k, 1 + d))
    means[:, 0] = np.sort(rng.uniform(0.0, 10.0, k))
    return rng.dirichlet(np.ones(k)), means, covs


def by_hand(weights, means, covs, t: float):
    """Eq. 3 for one time, one component at a time (law of total covariance)."""
    logs, cm, cc = [], [], []
    for w, m, c in zip(weights, means, covs, strict=True):
        logs.append(np.log(w) + multivariate_normal(m[0], c[0, 0]).logpdf(t))
        cm.append(m[1:] + c[1:, 0] / c[0, 0] * (t - m[0]))
        cc.append(c[1:, 1:] - np.outer(c[1:, 0], c[0, 1:]) / c[0, 0])
    h = np.exp(np.array(logs) - max(logs))
    h /= h.sum()
    mu = sum(hi * mi for hi, mi in zip(h, cm, strict=True))
    sigma = sum(hi * (ci + np.outer(mi - mu, mi - mu)) for hi, mi, ci in zip(h, cm, cc,
                                                                             strict=True))
    return mu, sigma


@pytest.mark.parametrize("d", [1, 2, 3])
def test_batch_with_own_times_equals_each_mixture_by_hand(d):
    rng = np.random.default_rng(d)
    mixtures = [mixture(rng, k, d) for k in (3, 3, 3)]
    weights = np.stack([m[0] for m in mixtures])
    means = np.stack([m[1] for m in mixtures])
    covs = np.stack([m[2] for m in mixtures])
    t = rng.uniform(-1.0, 11.0, size=(3, 7))  # (B, n): each mixture its own times
    x = rng.normal(size=(3, 7, d))
    mu, sigma = Conditioner(weights, means, covs).condition(t)
    logpdf, maha = conditional_logpdf(weights, means, covs, np.concatenate([t[..., None], x],
                                                                            axis=-1))
    assert mu.shape == (3, 7, d) and sigma.shape == (3, 7, d, d) and logpdf.shape == (3, 7)
    for b in range(3):
        for n in range(7):
            m_ref, s_ref = by_hand(weights[b], means[b], covs[b], t[b, n])
            np.testing.assert_allclose(mu[b, n], m_ref, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(sigma[b, n], s_ref, rtol=1e-9, atol=1e-12)
            diff = x[b, n] - m_ref
            assert maha[b, n] == pytest.approx(diff @ np.linalg.solve(s_ref, diff), rel=1e-8)
            assert logpdf[b, n] == pytest.approx(
                multivariate_normal(m_ref, s_ref).logpdf(x[b, n]), rel=1e-9, abs=1e-9)


def test_times_shared_by_the_batch_equal_times_per_mixture():
    rng = np.random.default_rng(7)
    mixtures = [mixture(rng, 4, 2) for _ in range(2)]
    weights = np.stack([m[0] for m in mixtures])
    means = np.stack([m[1] for m in mixtures])
    covs = np.stack([m[2] for m in mixtures])
    t = np.linspace(0.0, 10.0, 50)
    c = Conditioner(weights, means, covs)
    shared = c.condition(t)
    own = c.condition(np.stack([t, t]))
    for a, b in zip(shared, own, strict=True):
        np.testing.assert_array_equal(a, b)

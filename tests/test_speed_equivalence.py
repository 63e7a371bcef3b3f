"""The speed-ups of the EM E-step and the Monte Carlo check give the same numbers as a
straightforward reference computation (bit for bit where only the order of work changed)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from rlfd_cli.model import em


def _params(b: int, k: int, spread: float, seed: int) -> em.Params:
    """B mixtures of K components over (t, y1, y2), means up to ``spread`` sd apart (far
    components make most exp() arguments underflow), random SPD covariances."""
    rng = np.random.default_rng(seed)
    means = rng.normal(0.0, spread, (b, k, 1, 3))
    a = rng.normal(0.0, 0.3, (b, k, 1, 3, 3))
    covs = a @ np.swapaxes(a, -1, -2) + 0.05 * np.eye(3)
    weights = rng.dirichlet(np.ones(k), b)
    return em.Params(weights, means, covs)


def _reference(z: np.ndarray, p: em.Params, w: np.ndarray | None):
    """Responsibilities and per-sample log-likelihood by plain exp of log densities."""
    b, k = p.weights.shape
    zb = np.broadcast_to(z, (b, *z.shape[-2:]))
    lp = np.empty((b, k, zb.shape[1]))
    for i in range(b):
        for c in range(k):
            lp[i, c] = np.log(p.weights[i, c]) + multivariate_normal(
                p.means[i, c, 0], p.covs[i, c, 0]).logpdf(zb[i])
    top = lp.max(axis=1, keepdims=True)
    e = np.exp(lp - top)
    total = e.sum(axis=1, keepdims=True)
    r = e / total if w is None else e * w[:, None, :] / total
    return r, top[:, 0] + np.log(total[:, 0])


@pytest.mark.parametrize("spread", [0.5, 40.0])
@pytest.mark.parametrize("per_fit", [False, True])
def test_e_step_matches_plain_exponentials(spread: float, per_fit: bool) -> None:
    b, k, n = 3, 5, 200
    rng = np.random.default_rng(7)
    z = rng.normal(0.0, spread / 2, (b, n, 3)) if per_fit else rng.normal(0.0, spread / 2,
                                                                          (n, 3))
    p = _params(b, k, spread, 1)
    w = rng.uniform(0.0, 1.0, (b, n))
    phis = em.joint_features(z[:, None] if per_fit else z[None, None])
    phis = phis if per_fit else phis[0]
    ref_r, ref_lse = _reference(z, p, w)
    r, lse = em.e_step(phis, p, w)
    if spread > 1:  # the case the skipped exponentials are for
        assert (r == 0).mean() > 0.3
    np.testing.assert_allclose(lse, ref_lse, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(r, ref_r, rtol=1e-6, atol=1e-12)
    assert np.all(r[ref_r == 0] == 0)


def test_e_step_skipping_underflow_is_bit_identical() -> None:
    """Exponentiating only arguments >= UNDERFLOW (and 0 elsewhere) equals exponentiating
    everything, bit for bit; also through the kept transpose of per-fit samples."""
    rng = np.random.default_rng(3)
    b, k, n = 4, 9, 300
    z = rng.normal(0.0, 20.0, (b, n, 3))
    p = _params(b, k, 40.0, 2)
    phis = em.joint_features(z[:, None])
    lp = em.log_components(phis, p)
    shifted = lp - lp.max(axis=1, keepdims=True)
    assert (shifted < em.UNDERFLOW).mean() > 0.3
    plain = np.exp(shifted)
    plain_r = plain / plain.sum(axis=1, keepdims=True)
    for phis_t in (None, np.ascontiguousarray(np.swapaxes(phis, 1, 2))):
        r, _ = em.e_step(phis, p, phis_t=phis_t)
        assert np.array_equal(r, plain_r)
    assert np.all(np.exp(np.array([em.UNDERFLOW, em.UNDERFLOW - 1e3, -np.inf])) == 0.0)
    assert np.exp(em.UNDERFLOW + 2.0) > 0.0  # the boundary is not inside the range kept

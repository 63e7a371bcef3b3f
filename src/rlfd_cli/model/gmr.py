"""Gaussian mixture regression (paper eq. 3), vectorised over query times.

Conditions a GMM over (t, x1, ..., xD) on t and returns, for every query time, the mean and
full covariance of the conditional mixture matched to one Gaussian:

    h_i(t)      = pi_i N(t | mu_i,t, S_i,tt) / sum_j pi_j N(t | mu_j,t, S_j,tt)
    mu_i|t      = mu_i,x + S_i,xt / S_i,tt (t - mu_i,t)
    S_i|t       = S_i,xx - S_i,xt S_i,tx / S_i,tt
    mu(t)       = sum_i h_i(t) mu_i|t
    Sigma(t)    = sum_i h_i(t) (S_i|t + (mu_i|t - mu(t)) (mu_i|t - mu(t))^T)

The computation is the one batched conditioning of :mod:`rlfd_cli.model.conditioning`
(also the held-out score's); this module is its single-mixture face.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rlfd_cli.model.conditioning import Conditioner


def gmr(
    weights: ArrayLike, means: ArrayLike, covariances: ArrayLike, t: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Conditional mean and covariance of the mixture given time (eq. 3).

    Args:
        weights: (K,) mixing weights pi_i, summing to 1.
        means: (K, 1 + D) component means, column 0 is time (s), the rest positions (m).
        covariances: (K, 1 + D, 1 + D) component covariances, same column order.
        t: (n,) query times in s.

    Returns:
        mu: (n, D) conditional means in m; sigma: (n, D, D) conditional covariances in m^2.
    """
    mu, sigma = Conditioner(weights, means, covariances).condition(t)
    return mu[0], sigma[0]


def responsibilities(
    weights: NDArray[np.float64],
    mu_t: NDArray[np.float64],
    var_t: NDArray[np.float64],
    t: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Weights h_i(t) of each component given time, shape (n, K), rows summing to 1.

    Log-sum-exp. Where every component's density underflows even in logs (|z| > ~1e154),
    the component nearest in its own standard deviations takes all the weight.
    """
    mu_t = np.asarray(mu_t, dtype=float)
    var_t = np.asarray(var_t, dtype=float)
    means = np.column_stack([mu_t, np.zeros_like(mu_t)])
    covs = np.zeros((mu_t.shape[0], 2, 2))
    covs[:, 0, 0] = var_t
    covs[:, 1, 1] = 1.0
    c = Conditioner(weights, means, covs)
    return c.responsibilities(c._centred(t))[0].T

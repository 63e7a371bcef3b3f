"""Linear maps and pooled products of Gaussians, batched (task-parameterised GMM, issue 13).

References: Calinon 2016, "A tutorial on task-parameterized movement learning and retrieval",
eqs (3)-(5) for the map and the product.

* Map: x = A y + b with y ~ N(mu, Sigma) gives x ~ N(A mu + b, A Sigma A^T), for any
  invertible A. (pbdlib's ``lintrans`` maps the *precision* the same way, A Lambda A^T, which
  equals (A Sigma A^T)^-1 only when A^-1 = A^T, i.e. for orthonormal A; the gap frames here
  are scaled, so that would be wrong.)
* Pooled product: the frames all see the *same* samples, so they are not independent
  evidence; the plain product of P identical Gaussians would have covariance Sigma / P (a
  stiffness sqrt(P) too high). We use log-linear pooling with weights w_j summing to 1
  (a weighted geometric mean of the frame densities, renormalised):
  Lambda = sum_j w_j Lambda_j, mu = Lambda^-1 sum_j w_j Lambda_j mu_j. Identical frame
  Gaussians give that Gaussian back, and w_j = 1 for one frame is the plain product.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def linear_map(means: NDArray[np.float64], covs: NDArray[np.float64], A: NDArray[np.float64],
               b: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """N(mu, Sigma) mapped by x = A y + b: (A mu + b, A Sigma A^T), broadcast over leading
    axes. means (..., D), covs (..., D, D), A (..., D, D), b (..., D)."""
    mu = np.einsum("...ij,...j->...i", A, means) + b
    sigma = A @ covs @ np.swapaxes(A, -1, -2)
    return mu, 0.5 * (sigma + np.swapaxes(sigma, -1, -2))


def pooled_product(means: NDArray[np.float64], covs: NDArray[np.float64],
                   weights: NDArray[np.float64] | None = None
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Log-linear pooling of P Gaussians along axis -2 of means (..., P, D) and axis -3 of
    covs (..., P, D, D), weights (P,) summing to 1 (default 1/P each).

    Returns mean (..., D) and covariance (..., D, D). Each covariance is equilibrated (scaled
    to unit diagonal by the frames' mean diagonal) before it is inverted, so columns in s and
    m of very different size lose no precision.
    """
    means = np.asarray(means, dtype=float)
    covs = np.asarray(covs, dtype=float)
    p = means.shape[-2]
    w = np.full(p, 1.0 / p) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (p,) or not np.isclose(w.sum(), 1.0) or np.any(w < 0):
        raise ValueError(f"pooling weights must be {p} non-negative numbers summing to 1")
    scale = np.sqrt(np.diagonal(covs, axis1=-2, axis2=-1).mean(axis=-2))  # (..., D)
    outer = scale[..., :, None] * scale[..., None, :]
    unit = covs / outer[..., None, :, :]
    prec = np.linalg.inv(unit)  # (..., P, D, D), unit-free
    lam = np.einsum("p,...pij->...ij", w, prec)
    eta = np.einsum("p,...pij,...pj->...i", w, prec, means / scale[..., None, :])
    cov_unit = np.linalg.inv(lam)
    cov_unit = 0.5 * (cov_unit + np.swapaxes(cov_unit, -1, -2))
    mean = np.einsum("...ij,...j->...i", cov_unit, eta) * scale
    return mean, cov_unit * outer

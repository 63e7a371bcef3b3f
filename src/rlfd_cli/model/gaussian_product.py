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
* Relevance-pooled mean (:func:`relevance_pooled`): where the frames disagree (a layout
  unlike the demonstrated ones), the mean is pooled with each frame's position covariance
  widened by (lever * r_j)^2 I, r_j the distance (m) of the frame's mean from its origin: a
  frame predicts a point far from its origin only as well as its pose relative to the rest
  of the task is known, and an angle error lever (rad) of that pose moves the point by
  lever * r_j (to first order). So a frame speaks near its own origin (a gap's frame at the
  gap) and defers far from it. The covariance stays the plain pooled one: the spread (and
  so the stiffness) is what the demonstrations showed, not the layout's novelty.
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


#: A component covers its mean +- this many standard deviations (along its longest axis): r is
#: measured from the frame's origin to the nearest point of that extent.
REACH_SIGMAS = 2.0


def relevance_pooled(means: NDArray[np.float64], covs: NDArray[np.float64],
                     origins: NDArray[np.float64], lever: float
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`pooled_product` of (..., P, 1 + 2) Gaussians (time, then a position in m) whose
    mean is pooled with each frame's position block widened by (lever r_p)^2 I, r_p = |mean
    position - origins[p]| (m), origins (P, 2) m, lever rad (module docstring); the covariance
    is the plain pooled one. Frames that agree give their common mean for any lever (so one
    layout reproduces the plain model exactly); lever 0 is :func:`pooled_product`."""
    mean, cov = pooled_product(means, covs)
    if lever == 0.0:
        return mean, cov
    means = np.asarray(means, dtype=float)
    wide = np.array(covs, dtype=float)
    r = np.linalg.norm(means[..., 1:] - np.asarray(origins, dtype=float), axis=-1)  # (..., P)
    reach = REACH_SIGMAS * np.sqrt(np.linalg.eigvalsh(wide[..., 1:, 1:])[..., -1])
    r = np.maximum(r - reach, 0.0)
    extra = (lever * r) ** 2
    wide[..., 1, 1] += extra
    wide[..., 2, 2] += extra
    return pooled_product(means, wide)[0], cov

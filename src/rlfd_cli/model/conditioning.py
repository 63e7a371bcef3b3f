"""The one batched conditioning of a time-indexed mixture (paper eq. 3): GMR and its density.

Every use of eq. 3 goes through :class:`Conditioner`: GMR on the control grid
(:func:`rlfd_cli.model.gmr.gmr`, hence every schedule), the held-out score that chooses K
(:func:`conditional_logpdf`) and the task-parameterised reproduction (its world mixture is a
plain one). A batch of B mixtures over (t, x1..xD) is conditioned on t:

    h_i(t)   = pi_i N(t | mu_i,t, S_i,tt) / sum_j pi_j N(t | mu_j,t, S_j,tt)
    mu_i|t   = a_i + g_i t,  g_i = S_i,xt / S_i,tt,  a_i = mu_i,x - g_i mu_i,t
    S_i|t    = S_i,xx - g_i S_i,tx
    mu(t)    = sum_i h_i mu_i|t,   Sigma(t) = sum_i h_i (S_i|t + s_i s_i^T), s_i = mu_i|t - mu(t)

What does not depend on t (g, a, S_i|t, log pi_i - log sqrt(2 pi S_i,tt), 1/sqrt(S_i,tt)) is
computed once per mixture; per query the work is a handful of (B, K, n) array passes with the
components on a leading axis (sums over K add whole rows). The time axis is centred on the
mixture's mean time and the positions on its mean position, so no large absolute value enters
the spread terms. The weights h are computed with log-sum-exp; a query so far from every
component that every log density overflows takes the component nearest in its own standard
deviations, and components of weight 0 contribute nothing (no inf * 0).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

_PI2 = 2.0 * math.pi


class Conditioner:
    """B mixtures prepared for conditioning on time.

    weights (B, K) summing to 1 per mixture; means (B, K, 1 + D), covariances
    (B, K, 1 + D, 1 + D); column 0 is time (s), the rest positions (any units; m here).
    A single mixture may be given without the leading axis (then B = 1).
    """

    def __init__(self, weights: ArrayLike, means: ArrayLike, covariances: ArrayLike) -> None:
        w = np.asarray(weights, dtype=float)
        m = np.asarray(means, dtype=float)
        c = np.asarray(covariances, dtype=float)
        if w.ndim == 1:
            w, m, c = w[None], m[None], c[None]
        self.weights = w
        self.d = m.shape[-1] - 1
        mu_t = m[..., 0]  # (B, K)
        var_t = c[..., 0, 0]
        cov_xt = c[..., 1:, 0]  # (B, K, D)
        gain = cov_xt / var_t[..., None]
        self.cond_cov = c[..., 1:, 1:] - gain[..., :, None] * cov_xt[..., None, :]
        b, k, d = gain.shape
        self.cond_cov_t = np.ascontiguousarray(  # (B, D D, K): sum_i h_i S_i|t is a matmul
            self.cond_cov.reshape(b, k, d * d).transpose(0, 2, 1))
        self.t0 = (w * mu_t).sum(axis=1)  # (B,) the mixture's mean time
        self.x0 = np.einsum("bk,bkd->bd", w, m[..., 1:])  # (B, D) its mean position
        # mu_i|t = x0 + a + g (t - t0), a = mu_x - x0 - g (mu_t - t0); layout (B, K, D, 1).
        self.gain = gain[..., None]
        self.offset = (m[..., 1:] - self.x0[:, None] - gain * (mu_t - self.t0[:, None])[..., None]
                       )[..., None]
        self.mu_t = (mu_t - self.t0[:, None])[..., None]  # (B, K, 1), centred
        self.inv_sd = (1.0 / np.sqrt(var_t))[..., None]
        with np.errstate(divide="ignore"):  # weight 0 -> log 0 = -inf
            self.log_c = (np.log(w) - 0.5 * np.log(_PI2 * var_t))[..., None]
        self.used = w > 0

    def responsibilities(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """h (B, K, n) for centred times t (B or 1, 1, n)."""
        z = (t - self.mu_t) * self.inv_sd  # (B, K, n)
        with np.errstate(over="ignore", invalid="ignore"):
            log_p = z * z
            log_p *= -0.5
            log_p += self.log_c
        top = log_p.max(axis=1, keepdims=True)
        if np.isfinite(top).all():
            log_p -= top
            np.exp(log_p, out=log_p)
            log_p /= log_p.sum(axis=1, keepdims=True)
            return log_p
        return self._responsibilities_slow(log_p, top, np.abs(z))

    def _responsibilities_slow(self, log_p: NDArray, top: NDArray, z: NDArray) -> NDArray:
        """Where every component's density underflows even in logs (|z| > ~1e154), the
        component of weight > 0 nearest in its own standard deviations takes all the weight."""
        finite = np.isfinite(top[:, 0])  # (B, n)
        with np.errstate(invalid="ignore"):
            p = np.exp(log_p - top)
        p /= p.sum(axis=1, keepdims=True)
        h = np.where(finite[:, None], p, 0.0)
        near = np.argmin(np.where(self.used[..., None], z, np.inf), axis=1)  # (B, n)
        b, n = np.nonzero(~finite)
        h[b, near[b, n], n] = 1.0
        return h

    def _centred(self, t: ArrayLike) -> NDArray[np.float64]:
        """Times t (n,) shared by the batch or (B, n) one row per mixture, centred, as
        (B or 1, 1, n)."""
        tt = np.asarray(t, dtype=float)
        tt = np.atleast_1d(tt)
        if tt.ndim == 1:
            return (tt[None] - self.t0[:, None])[:, None]
        return (tt - self.t0[:, None])[:, None]

    def _moments(self, t: ArrayLike) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """h (B, K, n), the conditional means relative to mu(t) s (B, K, D, n), mu(t) - x0
        (B, D, n) and the mixture's conditional covariance Sigma(t) (B, D, D, n)."""
        tc = self._centred(t)
        h = self.responsibilities(tc)
        cm = self.offset + self.gain * tc[:, :, None]  # (B, K, D, n), relative to x0
        used = h > 0
        if not used.all():  # a component of weight 0 at t must not bring inf * 0 = NaN
            cm = np.where(used[:, :, None], cm, 0.0)
        hd = h[:, :, None]
        mu = (hd * cm).sum(axis=1)  # (B, D, n)
        cm -= mu[:, None]
        d = self.d
        b, _, n = h.shape
        sigma = np.matmul(self.cond_cov_t, h).reshape(b, d, d, n)
        hs = hd * cm
        for i in range(d):
            for j in range(i, d):
                v = (hs[:, :, i] * cm[:, :, j]).sum(axis=1)
                sigma[:, i, j] += v
                if j != i:
                    sigma[:, j, i] += v
        return h, cm, mu, sigma

    def condition(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """mu(t) (B, n, D) and Sigma(t) (B, n, D, D) at times t ((n,) or (B, n), s)."""
        _, _, mu, sigma = self._moments(t)
        mu += self.x0[:, :, None]
        return np.moveaxis(mu, -1, 1), np.moveaxis(sigma, -1, 1)

    def logpdf(self, t: ArrayLike, x: ArrayLike) -> tuple[NDArray[np.float64],
                                                          NDArray[np.float64]]:
        """log N(x | mu(t), Sigma(t)) (B, n) of positions x ((n, D) or (B, n, D)) at times t,
        and the squared Mahalanobis distance (B, n) of x from mu(t) under Sigma(t)."""
        mu, sigma = self.condition(t)
        diff = np.asarray(x, dtype=float) - mu
        chol = np.linalg.cholesky(sigma)
        y = np.linalg.solve(chol, diff[..., None])[..., 0]
        maha = np.einsum("bnd,bnd->bn", y, y)
        log_det = 2.0 * np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(-1)
        return -0.5 * (self.d * math.log(_PI2) + log_det + maha), maha


def conditional_logpdf(weights: ArrayLike, means: ArrayLike, covariances: ArrayLike,
                       samples: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """log N(x | mu(t), Sigma(t)) (B, N) of rows (t, x) of ``samples`` ((N, 1 + D) shared, or
    (B, N, 1 + D) one set per mixture) under B mixtures, and the squared Mahalanobis
    distance (B, N): the held-out score (eq. 3 as the controller uses it)."""
    z = np.asarray(samples, dtype=float)
    return Conditioner(weights, means, covariances).logpdf(z[..., 0], z[..., 1:])

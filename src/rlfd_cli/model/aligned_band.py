"""The mean path and band from the aligned demonstrations themselves (``rlfd fit --band
aligned``), instead of GMR's (eq. 3).

After the time alignment every demonstration is sampled at the same canonical instants g
(the fit rate). At each instant the demonstrations give a mean m(g) and a sample covariance
C(g) (ddof 1); both are smoothed in canonical time by a Gaussian kernel of standard
deviation h, and C gets a floor of (0.1 mm)^2 per axis. h is chosen as K is (docs/method.md
section 2): leave one demonstration out (with the fold's own alignment), build m and C from
the others, score the left-out one by its mean log density per instant, and keep the h
with the best median over the folds. The result goes through the same eqs 6-11 as GMR's
(:func:`rlfd_cli.model.schedule.schedule_of`).

Why (issue 18, "faithful in space"; ``experiments/aligned_band.py``): after the alignment
the demonstrations' own spread at a narrow place is the true one, but GMR at the K that
held-out demonstrations support smooths it over a component's width (1.5-2.6x the truth at
a pinch on most paced test sets), and its mean is piecewise linear in time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

#: Kernel widths tried (s of canonical time); 0: no smoothing.
H_GRID: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2, 0.4, 0.8)
#: Added to every covariance (m^2 per axis): the encoder's order, so that a covariance of
#: demonstrations that agree exactly is not singular.
COVARIANCE_FLOOR = 1e-8
#: The kernel is cut at this many standard deviations.
KERNEL_REACH = 4.0


def nearest_samples(tau: NDArray[np.float64], grid: NDArray[np.float64]) -> NDArray[np.intp]:
    """Index of the sample of ``tau`` (n,) s, increasing, nearest to each instant of ``grid``
    (m,) s (clipped to tau's range)."""
    grid = np.clip(grid, tau[0], tau[-1])
    i = np.clip(np.searchsorted(tau, grid), 1, len(tau) - 1)
    return i - ((grid - tau[i - 1]) < (tau[i] - grid))


def sample_aligned(aligned: list[NDArray[np.float64]], positions: list[NDArray[np.float64]],
                   t_end: float, count: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The canonical instants g (count,) s over [0, t_end] and every demonstration's
    position there, (n_demos, count, 2) m: each demonstration's sample nearest in its
    aligned time ``aligned[j]`` (N_j,) s."""
    g = np.linspace(0.0, t_end, count)
    return g, np.stack([x[nearest_samples(tau, g)]
                        for tau, x in zip(aligned, positions, strict=True)])


def kernel_smooth(values: NDArray[np.float64], step: float, h: float) -> NDArray[np.float64]:
    """``values`` (count, ...) on instants ``step`` s apart, each replaced by its Gaussian
    kernel average (sd ``h`` s, cut at KERNEL_REACH h; the weights renormalised at the ends,
    so a constant stays constant). h = 0 returns the values."""
    if h <= 0.0:
        return values
    reach = max(1, int(np.ceil(KERNEL_REACH * h / step)))
    offsets = np.arange(-reach, reach + 1) * step
    kernel = np.exp(-0.5 * (offsets / h) ** 2)
    count = values.shape[0]
    flat = values.reshape(count, -1)

    def centre(column: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.convolve(column, kernel)[reach:reach + count]  # any count and reach

    out = np.column_stack([centre(flat[:, c]) for c in range(flat.shape[1])])
    return (out / centre(np.ones(count))[:, None]).reshape(values.shape)


def moments(x: NDArray[np.float64], step: float, h: float,
            ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Smoothed mean (count, 2) m and covariance (count, 2, 2) m^2 of demonstrations x
    (n >= 2, count, 2) m at instants ``step`` s apart (module docstring)."""
    m = x.mean(axis=0)
    d = x - m
    cov = np.einsum("jci,jck->cik", d, d) / (x.shape[0] - 1)
    return kernel_smooth(m, step, h), kernel_smooth(cov, step, h) + COVARIANCE_FLOOR * np.eye(2)


def squared_distances(x: NDArray[np.float64], m: NDArray[np.float64],
                      cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """Squared Mahalanobis distance (count,) of x from m under cov: x, m (count, 2), cov
    (count, 2, 2)."""
    d = x - m
    return np.einsum("ci,cij,cj->c", d, np.linalg.inv(cov), d)


def mean_log_density(x: NDArray[np.float64], m: NDArray[np.float64],
                     cov: NDArray[np.float64]) -> float:
    """Mean over instants of log N(x | m, cov): x, m (count, 2), cov (count, 2, 2)."""
    quad = squared_distances(x, m, cov)
    return float(np.mean(-0.5 * quad - 0.5 * np.log(np.linalg.det(cov)) - np.log(2 * np.pi)))


@dataclass(frozen=True)
class BandChoice:
    """The kernel width chosen (s) and the held-out score of every width tried: per width,
    one mean log density per left-out demonstration (nats per instant); ``coverage``: per
    left-out demonstration, the share of its instants inside the chosen width's 3-sigma
    band (Mahalanobis distance <= 3; 98.9 % for a Gaussian)."""

    h_s: float
    scores: dict[float, list[float]]
    coverage: list[float]


def choose_width(folds: list[NDArray[np.float64]], step: float) -> BandChoice:
    """The width of H_GRID whose median held-out score is best. ``folds[j]`` (n, count, 2):
    every demonstration sampled as fold j aligns them (without demonstration j); fold j
    builds its moments from the others and scores demonstration j. Ties: the wider."""
    scores: dict[float, list[float]] = {}
    for h in H_GRID:
        per_fold = []
        for held, x in enumerate(folds):
            m, cov = moments(np.delete(x, held, axis=0), step, h)
            per_fold.append(mean_log_density(x[held], m, cov))
        scores[h] = per_fold
    best = max(reversed(H_GRID), key=lambda h: float(np.median(scores[h])))
    coverage = []
    for held, x in enumerate(folds):
        m, cov = moments(np.delete(x, held, axis=0), step, best)
        coverage.append(float(np.mean(squared_distances(x[held], m, cov) <= 9.0)))
    return BandChoice(best, scores, coverage)


def band_on_grid(g: NDArray[np.float64], m: NDArray[np.float64], cov: NDArray[np.float64],
                 t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """m (count, 2) and cov (count, 2, 2) at instants g, linearly interpolated to the
    control grid t (n,): mu (n, 2) m, sigma (n, 2, 2) m^2 (symmetric, positive definite as
    a convex combination of such)."""
    mu = np.column_stack([np.interp(t, g, m[:, i]) for i in range(2)])
    flat = np.column_stack([np.interp(t, g, cov[:, i, j]) for i in range(2) for j in range(2)])
    return mu, flat.reshape(-1, 2, 2)

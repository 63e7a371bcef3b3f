"""Every demonstration weighs the same at every canonical time (issue 18, "faithful in space").

The fit rows of aligned demonstrations are taken on the canonical time, the same number per
demonstration (pipeline.canonical_rows), not decimated on each demonstration's recorded
clock: there a hesitation absorbed by the warp, or a slow pace, put more rows of that
demonstration per canonical second and pulled GMR's mean towards it."""

from __future__ import annotations

import numpy as np
import pytest

from rlfd_cli.model.pipeline import (
    FitOptions,
    canonical_count,
    canonical_rows,
    fit_demonstrations,
    prepare_fit,
)

PROFILE = {"f_max": 10.0, "k_max": 1800.0, "tau": 0.15}


def test_canonical_rows_hand_case():
    """Two trials on a known warp: rows at the same equally spaced canonical instants, and
    positions interpolated between recorded samples (x = 2 t', y = 1 - t' in the trial's own
    time t' = tau^2 / 2 for tau in [0, 2]: at tau the row is (2 t', 1 - t'))."""
    tau = np.linspace(0.0, 2.0, 2001)
    own = tau ** 2 / 2
    x_a = np.column_stack([2 * own, 1 - own])
    x_b = np.column_stack([np.full_like(tau, 0.5), tau])
    rows, groups = canonical_rows([tau, tau], [x_a, x_b], 2.0, 5)
    grid = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    np.testing.assert_array_equal(groups, [0] * 5 + [1] * 5)
    np.testing.assert_allclose(rows[:5, 0], grid)
    np.testing.assert_allclose(rows[5:, 0], grid)
    np.testing.assert_allclose(rows[:5, 1], grid ** 2, atol=1e-6)  # 2 * tau^2 / 2
    np.testing.assert_allclose(rows[:5, 2], 1 - grid ** 2 / 2, atol=1e-6)
    np.testing.assert_allclose(rows[5:, 1:], np.column_stack([np.full(5, 0.5), grid]))
    assert canonical_count(2.0, 25.0) == 51 and canonical_count(0.01, 25.0) == 2


def _mirrored(hold_s: float = 1.0, noise: float = 0.0):
    """Three demonstrations of a 0.2 m straight reach along x1 at normal offsets -2, 0, +2 mm:
    the -2 mm one slow (14 s) and stopping for hold_s at mid-way, the others 10 s and 7 s.
    The true mean path is the x1 axis at every progress; ``noise`` m of white noise."""
    rng = np.random.default_rng(0)
    dt = 1e-3
    times, positions = [], []
    for offset, moving, hold in ((-2e-3, 14.0, hold_s), (0.0, 10.0, 0.0), (2e-3, 7.0, 0.0)):
        t = np.arange(0.0, moving + hold + dt / 2, dt)
        at = 0.5 * moving
        clock = np.where(t < at, t, np.where(t < at + hold, at, t - hold))
        u = np.clip(clock / moving, 0.0, 1.0)
        s = u ** 3 * (10 - 15 * u + 6 * u * u)
        times.append(t)
        x = np.column_stack([0.2 * s, np.full_like(s, offset)])
        positions.append(x + rng.normal(0.0, noise, x.shape))
    return times, positions


def test_every_demonstration_has_equally_many_rows_per_canonical_second():
    times, positions = _mirrored()
    prepared = prepare_fit(times, positions, FitOptions(k=4))
    t, groups = prepared.samples[:, 0], prepared.groups
    edges = np.linspace(0.0, prepared.t_end, 11)
    counts = np.array([np.histogram(t[groups == j], edges)[0] for j in range(3)])
    assert np.ptp(counts, axis=0).max() <= 1  # the same in every tenth, up to a bin edge
    assert prepared.fold_samples is not None
    for rows in prepared.fold_samples:  # each fold on its own canonical time, same shape
        assert rows.shape == prepared.samples.shape


@pytest.mark.parametrize("alignment", ["dtw", "normalised"])
def test_one_component_mean_is_the_unweighted_mean_of_the_demonstrations(alignment):
    """K = 1: GMR's mean is the least-squares line of x2 on t over all rows. With the same
    canonical instants for every trial and constant offsets -2, 0, +2 mm, that line is flat
    at their unweighted mean, 0 (up to the 0.1 mm noise's mean). Rows in proportion to the
    recorded durations (15, 10, 7 s) gave (-2 * 15 + 2 * 7) / 32 = -0.5 mm."""
    times, positions = _mirrored(noise=1e-4)
    fit = fit_demonstrations(times, positions, **PROFILE,
                             options=FitOptions(k=1, time_alignment=alignment))
    mu = fit.schedule.mu
    inside = (mu[:, 0] > 0.01) & (mu[:, 0] < 0.19)
    assert np.abs(mu[inside, 1]).max() < 0.02e-3


def test_a_slow_hesitating_demonstration_does_not_pull_the_mean():
    """K = 3 on aligned time: the mean path stays within 0.1 mm of the x1 axis wherever it
    moves (measured 0.01 mm; 0.56 mm with rows on the recorded clock)."""
    times, positions = _mirrored(noise=1e-4)
    fit = fit_demonstrations(times, positions, **PROFILE, options=FitOptions(k=3))
    mu = fit.schedule.mu
    inside = (mu[:, 0] > 0.01) & (mu[:, 0] < 0.19)
    assert np.abs(mu[inside, 1]).max() < 0.1e-3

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


@pytest.mark.parametrize("k", [1, 2, 9])
def test_e_step_skipping_underflow_is_bit_identical(k: int) -> None:
    """Exponentiating only arguments >= UNDERFLOW (and 0 elsewhere) equals exponentiating
    everything, bit for bit; also through the kept transpose of per-fit samples."""
    rng = np.random.default_rng(3)
    b, n = 6, 1382
    z = rng.normal(0.0, 20.0, (b, n, 3))
    p = _params(b, k, 40.0, 2)
    phis = em.joint_features(z[:, None])
    lp = em.log_components(phis, p)
    shifted = lp - lp.max(axis=1, keepdims=True)
    assert k == 1 or (shifted < em.UNDERFLOW).mean() > 0.3
    plain = np.exp(shifted)
    total = plain.sum(axis=1, keepdims=True)
    plain_r = plain / total
    plain_lse = lp.max(axis=1) + np.log(total[:, 0])
    for phis_t in (None, np.ascontiguousarray(np.swapaxes(phis, 1, 2))):
        r, lse = em.e_step(phis, p, phis_t=phis_t)
        assert np.array_equal(r, plain_r)
        assert np.array_equal(lse, plain_lse)
    assert np.all(np.exp(np.array([em.UNDERFLOW, em.UNDERFLOW - 1e3, -np.inf])) == 0.0)
    assert np.exp(em.UNDERFLOW + 2.0) > 0.0  # the boundary is not inside the range kept


# -- the Monte Carlo check -------------------------------------------------------------------
def _walls_reference(x1: np.ndarray, x2: np.ndarray, gaps, reach: float):
    """Every block on every run, in time order (the plain loop the bounds skip from)."""
    from rlfd_cli.geometry import min_clearance_batch
    from rlfd_cli.sim.montecarlo import BLOCK, first_passages

    n, b = x1.shape
    clearance = np.full((b, len(gaps)), np.inf)
    passage = np.full((b, len(gaps)), np.inf)
    for a in range(0, n, BLOCK):
        end = min(a + BLOCK + 1, n)
        if end - a < 2:
            continue
        for j, gap in enumerate(gaps):
            part = min_clearance_batch(x1[a:end], x2[a:end], gap, reach)
            clearance[:, j] = np.minimum(clearance[:, j], part)
            todo = ~np.isfinite(passage[:, j])
            found = first_passages(x1[a:end], x2[a:end], gap) + a
            passage[:, j] = np.where(todo, found, passage[:, j])
    return clearance, passage


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_walls_skip_only_blocks_that_cannot_change_the_result(seed: int) -> None:
    """Paths wandering through, along and past the sample task's walls (some touching or
    crossing a solid piece, one with NaN samples): the bounded per-block scoring gives the
    plain all-blocks result bit for bit."""
    from rlfd_cli.files.task import load_task
    from rlfd_cli.sim.montecarlo import BLOCK, _walls
    from sim_helpers import SAMPLE_TASK

    task = load_task(SAMPLE_TASK).task
    gaps = list(task.gaps)
    rng = np.random.default_rng(seed)
    n, b = 3 * BLOCK + 77, 24
    start = np.array(task.start, dtype=float)
    goal = np.array(task.goal.position, dtype=float)
    s = np.linspace(0.0, 1.0, n)[:, None]
    wobble = np.cumsum(rng.normal(0.0, 6e-4, (n, b, 2)), axis=0)
    path = start + (goal - start) * s[..., None] + wobble  # (n, B, 2)
    x1, x2 = path[..., 0].copy(), path[..., 1].copy()
    x1[:, 0] = gaps[0].centre[0]  # one run straight along a wall's normal line
    x2[:BLOCK // 2, 1] = x2[BLOCK // 2, 1]  # one resting at the start
    x1[BLOCK + 5: BLOCK + 9, 2] = np.nan  # one with missing samples
    clearance = np.full((b, len(gaps)), np.inf)
    passage = np.full((b, len(gaps)), np.inf)
    _walls(x1, x2, gaps, task.reach, clearance, passage)
    ref_c, ref_p = _walls_reference(x1, x2, gaps, task.reach)
    assert np.array_equal(clearance, ref_c, equal_nan=True)
    assert np.array_equal(passage, ref_p, equal_nan=True)
    assert (clearance < 0.01).any() and np.isfinite(passage).any()  # near walls and through


def test_gathered_table_reads_match_the_float_tick() -> None:
    """On the progress reference B runs side by side (one gather of the stacked table per
    tick) command bit for bit what each run does alone on Python floats."""
    from rlfd_cli.control.phase import PHASE_LAW
    from rlfd_cli.control.tnvic import TNVIC, control_table
    from rlfd_cli.tickmath import ArrayOps
    from sim_helpers import limits, make_schedule

    n, b = 400, 5
    t = np.arange(n) * 1e-3
    mu = np.column_stack([0.1 + 0.2 * t, 0.1 + 0.05 * np.sin(3 * t)])
    theta = np.arctan2(np.gradient(mu[:, 1]), np.gradient(mu[:, 0]))
    sched = make_schedule(mu, theta, 800.0 + 400 * np.sin(t), 1200.0)
    lim = limits()
    table = control_table(sched, lim, PHASE_LAW)
    rng = np.random.default_rng(5)
    hand = mu[None] + rng.normal(0.0, 2e-3, (b, n, 2)) + np.linspace(0, 0.01, n)[None, :, None]
    force = rng.normal(0.0, 3.0, (b, n, 2))
    batch = TNVIC(table, lim, ops=ArrayOps, batch=b)
    alone = [TNVIC(table, lim) for _ in range(b)]
    for i in range(n):
        got = batch.step(hand[:, i, 0], hand[:, i, 1], force[:, i, 0], force[:, i, 1])
        for k, ctrl in enumerate(alone):
            one = ctrl.step(*(float(v) for v in (hand[k, i, 0], hand[k, i, 1],
                                                  force[k, i, 0], force[k, i, 1])))
            assert (got[0][k], got[1][k], batch.j[k]) == (one[0], one[1], ctrl.j)

"""Task-parameterised GMM (issue 13): Gaussian maps and pooled products against independent
computations, the tempered EM's algebra, single-layout reproduction against the plain model,
equivariance, generalisation to a moved gap, K selection and the ends on a new layout.

Demonstrations are synthetic (smooth paths through the gaps with noise), made here: fast, and
their geometry is known exactly."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from conftest import via_curve
from rlfd_cli.geometry import passage_normal
from rlfd_cli.model import em
from rlfd_cli.model import gmm as gm
from rlfd_cli.model import tpgmm as tp
from rlfd_cli.model.gaussian_product import linear_map, pooled_product
from rlfd_cli.model.gmr import gmr
from rlfd_cli.model.pipeline import FitOptions, end_statistics, fit_demonstrations
from rlfd_cli.task.frames import task_frames
from test_task_frames import layout

PROFILE = {"f_max": 10.0, "k_max": 1800.0, "tau": 0.15}


# -- synthetic demonstrations ------------------------------------------------------------------
def demonstration(task, rng: np.random.Generator, *, rate: float = 50.0,
                  duration: float = 6.0, lateral: float = 0.003, noise: float = 0.0005,
                  fraction: dict[str, float] | None = None):
    """A → each gap (straight through it, 3 cm either side, a random offset of sd ``lateral``
    along the wall, or ``fraction[name]`` of its width) → B, minimum-jerk timing, white noise
    of sd ``noise`` (m)."""
    a, b = task.start_array, task.goal_array
    via, before = [a], a
    for i, gap in enumerate(task.gaps):
        after = b if i == len(task.gaps) - 1 else task.gaps[i + 1].centre_array
        n = passage_normal(gap)
        n = n if n @ (after - before) > 0 else -n
        shift = (fraction[gap.name] * gap.width if fraction and gap.name in fraction
                 else rng.normal(0.0, lateral))
        c = gap.centre_array + shift * np.array([-n[1], n[0]])
        via += [c - 0.03 * n, c, c + 0.03 * n]
        before = gap.centre_array
    via.append(b)
    t = np.arange(round(duration * rate) + 1) / rate
    s = t / duration
    x = via_curve(10 * s**3 - 15 * s**4 + 6 * s**5, np.array(via))
    return t, x + rng.normal(0.0, noise, x.shape)


def demos_on(tasks, per_layout: int, seed: int = 0, **kwargs):
    rng = np.random.default_rng(seed)
    times, positions, frames = [], [], []
    for task in tasks:
        for _ in range(per_layout):
            t, x = demonstration(task, rng, **kwargs)
            times.append(t)
            positions.append(x)
            frames.append(task_frames(task))
    return times, positions, frames


def crossing(mu: np.ndarray, gap) -> np.ndarray:
    """Where the path mu (n, 2) first crosses the gap's wall line (linear interpolation)."""
    n = passage_normal(gap)
    d = (mu - gap.centre_array) @ n
    i = int(np.flatnonzero(np.sign(d[:-1]) != np.sign(d[1:]))[0])
    s = d[i] / (d[i] - d[i + 1])
    return mu[i] + s * (mu[i + 1] - mu[i])


# -- Gaussian maps and pooled products ---------------------------------------------------------
def test_linear_map_of_a_gaussian_matches_sample_moments_for_a_non_orthonormal_map():
    rng = np.random.default_rng(1)
    mu = np.array([1.0, -0.02, 0.03])
    root = rng.normal(size=(3, 3))
    sigma = root @ root.T + 0.1 * np.eye(3)
    big = np.array([[1.0, 0, 0], [0, 0.0, -0.025], [0, 1.0, 0.0]])  # a scaled gap frame
    off = np.array([0.0, 0.30, 0.18])
    m, s = linear_map(mu, sigma, big, off)
    y = rng.multivariate_normal(mu, sigma, size=400_000) @ big.T + off
    se = np.sqrt(np.diag(s) / y.shape[0])
    assert np.all(np.abs(y.mean(axis=0) - m) < 5 * se)
    np.testing.assert_allclose(np.cov(y.T), s, rtol=0.02, atol=2e-3 * np.abs(s).max())
    # The pbdlib-style map of the precision, A Lambda A^T, is another matrix for this A...
    wrong = np.linalg.inv(big @ np.linalg.inv(sigma) @ big.T)
    assert np.abs(wrong - s).max() > 0.1 * np.abs(s).max()
    # ...and the same one for an orthonormal A.
    q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    np.testing.assert_allclose(np.linalg.inv(q @ np.linalg.inv(sigma) @ q.T),
                               linear_map(mu, sigma, q, off)[1], rtol=1e-10)


def test_pooled_product_of_two_1d_gaussians_by_hand():
    m1, v1, m2, v2 = 0.01, 4e-6, 0.02, 1e-6
    mean, cov = pooled_product(np.array([[m1], [m2]]), np.array([[[v1]], [[v2]]]))
    lam = 0.5 / v1 + 0.5 / v2
    assert cov[0, 0] == pytest.approx(1 / lam, rel=1e-12)  # 1.6e-6
    assert mean[0] == pytest.approx((0.5 * m1 / v1 + 0.5 * m2 / v2) / lam, rel=1e-12)  # 0.018
    # weight 1 on one frame gives that frame; identical frames give the Gaussian itself,
    # not Sigma / P as the plain product would
    mean, cov = pooled_product(np.array([[m1], [m2]]), np.array([[[v1]], [[v2]]]),
                               np.array([1.0, 0.0]))
    assert (mean[0], cov[0, 0]) == pytest.approx((m1, v1), rel=1e-12)
    mean, cov = pooled_product(np.full((4, 1), m1), np.full((4, 1, 1), v1))
    assert (mean[0], cov[0, 0]) == pytest.approx((m1, v1), rel=1e-12)
    with pytest.raises(ValueError, match="summing to 1"):
        pooled_product(np.zeros((2, 1)), np.ones((2, 1, 1)), np.array([1.0, 1.0]))


def test_pooled_product_in_2d_is_the_normalised_weighted_geometric_mean():
    """Against the density itself: exp(sum_p w_p log N_p) normalised on a grid, moments
    by quadrature."""
    means = np.array([[0.0, 0.01], [0.004, -0.003], [-0.002, 0.0]])
    covs = np.array([[[4e-5, 1e-5], [1e-5, 2e-5]], [[1e-5, -4e-6], [-4e-6, 3e-5]],
                     [[2e-5, 0.0], [0.0, 2e-5]]])
    w = np.array([0.5, 0.3, 0.2])
    mean, cov = pooled_product(means, covs, w)
    g = np.linspace(-0.03, 0.04, 701)
    xx, yy = np.meshgrid(g, g, indexing="ij")
    pts = np.column_stack([xx.ravel(), yy.ravel()])
    logd = sum(wj * multivariate_normal(m, c).logpdf(pts) for wj, m, c in zip(w, means, covs,
                                                                             strict=True))
    dens = np.exp(logd - logd.max())
    dens /= dens.sum()
    m_num = dens @ pts
    c_num = (pts - m_num).T @ ((pts - m_num) * dens[:, None])
    np.testing.assert_allclose(mean, m_num, atol=1e-7)
    np.testing.assert_allclose(cov, c_num, rtol=1e-3, atol=1e-9)


# -- the EM's algebra --------------------------------------------------------------------------
def random_params(rng, b=2, k=3, p=3):
    roots = rng.normal(size=(b, k, p, 3, 3))
    covs = roots @ np.swapaxes(roots, -1, -2) + 0.3 * np.eye(3)
    weights = rng.dirichlet(np.ones(k), size=b)
    return em.Params(weights, rng.normal(size=(b, k, p, 3)), covs)


def frame_samples(rng, p=3, n=40):
    z = rng.normal(size=(p, n, 3))
    z[:, :, 0] = z[0, :, 0]  # the time column is shared by the frames
    return z


def test_tempered_e_step_matches_scipy_densities():
    rng = np.random.default_rng(2)
    z, params = frame_samples(rng), random_params(rng)
    resp, lse = em.e_step(em.joint_features(z), params)
    for b in range(2):
        log = np.array([np.log(params.weights[b, k]) + sum(
            multivariate_normal(params.means[b, k, j], params.covs[b, k, j]).logpdf(z[j]) / 3
            for j in range(3)) for k in range(3)])  # (K, N)
        top = log.max(axis=0)
        total = top + np.log(np.exp(log - top).sum(axis=0))
        np.testing.assert_allclose(lse[b], total, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(resp[b], np.exp(log - total), atol=1e-12)


def test_m_step_gives_each_frames_weighted_moments_plus_the_floor():
    rng = np.random.default_rng(3)
    z = frame_samples(rng)
    resp = rng.dirichlet(np.ones(2), size=(1, 40)).transpose(0, 2, 1)  # (1, K=2, N)
    w = rng.uniform(0.0, 1.0, size=(1, 40))
    p = em.m_step(em.joint_features(z), resp * w[:, None, :], w.sum(axis=1), 3, 3)
    for k in range(2):
        r = resp[0, k] * w[0]
        assert p.weights[0, k] == pytest.approx(r.sum() / w.sum(), rel=1e-12)
        for j in range(3):
            np.testing.assert_allclose(p.means[0, k, j], r @ z[j] / r.sum(), rtol=1e-10)
            cov = np.cov(z[j].T, aweights=r, bias=True) + gm.REG_COVAR * np.eye(3)
            np.testing.assert_allclose(p.covs[0, k, j], cov, rtol=1e-9, atol=1e-12)


def test_parameter_count_is_the_plain_models_for_one_frame():
    for k in (1, 4, 12):
        plain = (k - 1) + 3 * k + 6 * k
        assert tp.n_parameters(k, 1) == plain
        assert tp.n_parameters(k, 4) == plain + 3 * 7 * k  # 7 more per component per frame


#: Single-layout reproduction vs the plain fit (issue 13 section 2): with one layout
#: fit_tpgmm solves the plain GMM (the tempered likelihood is the plain one times a constant)
#: and expresses it in the frames, so the two agree to round-off for every K and seed: measured
#: 2e-14 m on mu and 2e-10 relative on sigma and k. Before this reduction, two different EM
#: runs agreed only where they reached the same optimum (9 of 18 (seed, K) pairs, K = 3..8).
#: test_one_layout_em_is_the_plain_em still checks the general EM's algebra on one layout.
MU_TOL_M = 1e-9
SIGMA_RTOL = 1e-6


def test_one_layout_em_is_the_plain_em():
    """The plain fit's converged GMM mapped into the 4 frames: the tempered E-step gives the
    plain E-step's responsibilities exactly, and one M-step maps back to the plain M-step's
    parameters (up to the covariance floor, 1e-6 of each column's variance)."""
    from rlfd_cli.model.pipeline import aligned_times, fit_samples_grouped

    task = layout()
    times, positions, frames = demos_on([task], 4, seed=9)
    plain = fit_demonstrations(times, positions, **PROFILE, options=FitOptions(k=5))
    aligned, _ = aligned_times(times, "raw")
    samples, demo_of = fit_samples_grouped(aligned, positions, 25.0)
    zw, c_w, s_w = gm._standardise(samples)
    g = plain.gmm
    plain_std = em.Params(g.weights[None], ((g.means - c_w) / s_w)[None, :, None],
                          (g.covariances / np.outer(s_w, s_w))[None, :, None])
    phi_plain = em.joint_features(zw[None])  # one identity frame
    resp_plain, _ = em.e_step(phi_plain, plain_std)
    new_plain = em.m_step(phi_plain, resp_plain, np.array([zw.shape[0]], dtype=float), 1, 3)

    f = frames[0]
    y = tp._frame_samples(samples, demo_of, frames)  # (P, N, 3)
    centre, scale = y.mean(axis=1), y.std(axis=1)
    big, off = tp._time_blocks(f)
    inv = np.linalg.inv(big)
    m_f = np.einsum("pij,kpj->kpi", inv, g.means[:, None] - off[None])
    c_f = inv[None] @ g.covariances[:, None] @ np.swapaxes(inv, -1, -2)[None]
    params = em.Params(g.weights[None], ((m_f - centre) / scale)[None],
                       (c_f / (scale[:, :, None] * scale[:, None, :]))[None])
    phis = em.joint_features((y - centre[:, None]) / scale[:, None])
    resp, _ = em.e_step(phis, params)
    np.testing.assert_allclose(resp, resp_plain, atol=1e-9)
    new = em.m_step(phis, resp, np.array([zw.shape[0]], dtype=float), f.n_frames, 3)
    means = new.means[0] * scale + centre
    covs = new.covs[0] * (scale[:, :, None] * scale[:, None, :])
    world_m, world_c = tp.world_gaussians(means, covs, f)  # (K, P, 3), (K, P, 3, 3)
    expect_m = new_plain.means[0, :, 0] * s_w + c_w
    expect_c = new_plain.covs[0, :, 0] * np.outer(s_w, s_w)
    np.testing.assert_allclose(new.weights, new_plain.weights, atol=1e-12)
    for j in range(4):
        np.testing.assert_allclose(world_m[:, j], expect_m, atol=1e-9)
        np.testing.assert_allclose(world_c[:, j], expect_c, rtol=1e-3,
                                   atol=1e-5 * np.abs(expect_c).max())


@pytest.mark.parametrize("k,seed", [(4, 0), (6, 1),
                                    pytest.param(None, 4, marks=pytest.mark.slow)])
def test_single_layout_reproduction_equals_the_plain_model(k, seed):
    task = layout()
    times, positions, frames = demos_on([task], 5, seed=seed)
    options = FitOptions(k=k)  # None: K by the default rule (cv), which must agree too
    model, selection = tp.fit_tpgmm(times, positions, frames, options)
    plain = fit_demonstrations(times, positions, **PROFILE,
                               options=FitOptions(k=k, band="gmr"))  # GMR's, as TP's
    k = plain.gmm.n_components if k is None else k
    assert selection.chosen == k and model.means.shape == (k, 4, 3)
    f = task_frames(task)
    schedule = tp.reproduce_schedule(model, f, t_end=model.t_end, **PROFILE,
                                     anchor=tp.layout_anchor(model, f))
    ref = plain.schedule
    np.testing.assert_array_equal(schedule.t, ref.t)
    assert np.abs(schedule.mu - ref.mu).max() <= MU_TOL_M
    np.testing.assert_allclose(schedule.sigma_n, ref.sigma_n, rtol=SIGMA_RTOL)
    np.testing.assert_allclose(schedule.sigma_t, ref.sigma_t, rtol=SIGMA_RTOL)
    np.testing.assert_allclose(schedule.k_n, ref.k_n, rtol=SIGMA_RTOL)
    # The unpooled product (Calinon's eq. 5, weights 1) of the same frame Gaussians, computed
    # directly: sigma(t) would be sqrt(P) = 2 times smaller in each axis (det 4x smaller).
    mu_w, sigma_w = tp.world_gaussians(model.means, model.covariances, f)
    lam_p = np.linalg.inv(sigma_w)
    lam = lam_p.sum(axis=1)
    mean_prod = np.linalg.solve(lam, np.einsum("kpij,kpj->ki", lam_p, mu_w)[..., None])[..., 0]
    world = tp.world_mixture(model, f)
    t = ref.t[::250]
    _, s_pool = gmr(world.weights, world.means, world.covariances, t)
    _, s_prod = gmr(world.weights, mean_prod, np.linalg.inv(lam), t)
    assert np.median(np.sqrt(np.linalg.det(s_pool) / np.linalg.det(s_prod))) > 3.5


def test_ends_on_the_demonstrated_layout_are_the_plain_end_statistics_and_follow_a_new_one():
    task = layout()
    times, positions, frames = demos_on([task], 4, seed=5)
    ends = tp.frame_end_statistics(times, positions, frames)
    plain = end_statistics(times, positions)
    anchor = tp.layout_anchor(ends, frames[0])
    np.testing.assert_allclose(anchor.start, plain["start_mean_m"], atol=1e-15)
    np.testing.assert_allclose(anchor.end, plain["end_mean_m"], atol=1e-15)
    assert (anchor.start_at_rest, anchor.end_at_rest) == (plain["start_at_rest"],
                                                          plain["end_at_rest"])
    moved = tp.layout_anchor(ends, task_frames(layout(rotate_deg=90.0, offset=(0.5, 0.0))))
    rot = np.array([[0.0, -1.0], [1.0, 0.0]])
    np.testing.assert_allclose(moved.start, rot @ plain["start_mean_m"] + [0.5, 0.0],
                               atol=1e-12)
    np.testing.assert_allclose(moved.end, rot @ plain["end_mean_m"] + [0.5, 0.0], atol=1e-12)


# -- several layouts ---------------------------------------------------------------------------
SHIFTS = (-0.02, 0.0, 0.02)  # gap D moved along its wall (x1), m


def moved_layouts(**kwargs):
    return [layout(shift_d=(s, 0.0), **kwargs) for s in SHIFTS]


def test_rotating_and_translating_everything_rotates_and_translates_the_reproduction():
    angle, offset = 35.0, np.array([0.1, -0.2])
    th = np.deg2rad(angle)
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    times, positions, frames = demos_on(moved_layouts(), 2, seed=2)
    moved_frames = [task_frames(t) for t in moved_layouts(rotate_deg=angle, offset=offset)
                    for _ in range(2)]
    moved_positions = [x @ rot.T + offset for x in positions]
    options = FitOptions(k=5)
    model, _ = tp.fit_tpgmm(times, positions, frames, options)
    model_r, _ = tp.fit_tpgmm(times, moved_positions, moved_frames, options)
    new = layout(shift_d=(0.01, 0.0))
    new_r = layout(shift_d=(0.01, 0.0), rotate_deg=angle, offset=tuple(offset))
    a = tp.reproduce_schedule(model, task_frames(new), t_end=model.t_end, **PROFILE,
                              anchor=tp.layout_anchor(model, task_frames(new)))
    b = tp.reproduce_schedule(model_r, task_frames(new_r), t_end=model.t_end, **PROFILE,
                              anchor=tp.layout_anchor(model_r, task_frames(new_r)))
    np.testing.assert_allclose(b.mu, a.mu @ rot.T + offset, atol=1e-9)
    np.testing.assert_allclose(b.sigma, rot @ a.sigma @ rot.T, rtol=1e-6, atol=1e-15)
    np.testing.assert_allclose(b.k_n, a.k_n, rtol=1e-6)
    np.testing.assert_allclose(b.theta, a.theta + th, atol=1e-6)


@pytest.mark.slow
def test_generalises_to_a_gap_moved_between_the_demonstrated_ones():
    times, positions, frames = demos_on(moved_layouts(), 4, seed=3)
    model, _ = tp.fit_tpgmm(times, positions, frames, FitOptions(k=6))
    new = layout(shift_d=(0.01, 0.0))
    f = task_frames(new)
    mu = tp.reproduce_schedule(model, f, t_end=model.t_end, **PROFILE,
                               anchor=tp.layout_anchor(model, f)).mu
    for gap in new.gaps:
        assert np.linalg.norm(crossing(mu, gap) - gap.centre_array) < 0.003
    # the plain model of the original layout passes D where D used to be, 1 cm off
    middle = [i for i, fr in enumerate(frames) if np.allclose(fr.b[2], [0.30, 0.18])]
    plain = fit_demonstrations([times[i] for i in middle], [positions[i] for i in middle],
                               **PROFILE, options=FitOptions(k=6))
    off = np.linalg.norm(crossing(plain.schedule.mu, new.gaps[1]) - new.gaps[1].centre_array)
    assert off > 0.008


def test_a_resized_gap_moves_the_passage_with_the_opening():
    """Demonstrations pass D a third of the opening off centre on 2.5 and 3.5 cm gaps (8.3
    and 11.7 mm). Reproduced, the offset grows with the width (the gap frame's wall axis is
    scaled by it), but only part of the way: the other frames, in m, see the passage at
    8-12 mm whatever the width, and with a few components the gap frame is not the most
    consistent one (measured: 6.7, 7.3, 7.6 mm on 2.5, 3.5, 5 cm at K = 6)."""
    rng = np.random.default_rng(4)
    times, positions, frames = [], [], []
    for width in (0.025, 0.035):
        task = layout(width_d=width)
        for _ in range(3):
            t, x = demonstration(task, rng, fraction={"D": 1 / 3})
            times.append(t)
            positions.append(x)
            frames.append(task_frames(task))
    model, _ = tp.fit_tpgmm(times, positions, frames, FitOptions(k=6))
    offsets = []
    for width in (0.025, 0.035, 0.05):
        new = layout(width_d=width)
        mu = tp.reproduce_schedule(model, task_frames(new), t_end=model.t_end, **PROFILE).mu
        offsets.append(0.30 - crossing(mu, new.gaps[1])[0])
    assert 0.004 < offsets[0] < offsets[1] < offsets[2] < 0.05 / 3


@pytest.mark.slow
def test_cv_rule_scores_held_out_demonstrations_on_their_own_layout_and_stops_early():
    times, positions, frames = demos_on(moved_layouts(), 2, seed=6, duration=4.0,
                                        noise=0.003, lateral=0.006)
    # Over raw time, so that one fold can be recomputed below without the alignment; a range
    # wide enough for the paired rule to stop inside it.
    raw = FitOptions(k_range=(1, 16), time_alignment="raw")
    _, sel_cv = tp.fit_tpgmm(times, positions, frames, raw)
    _, sel_all = tp.fit_tpgmm(times, positions, frames, replace(raw, k_rule="bic"))
    assert sel_all.rule_name == "bic" and sel_cv.rule_name == "cv"
    np.testing.assert_array_equal(sel_all.k_values, np.arange(1, 17))
    n = sel_cv.k_values.size
    # the sweep stopped LOOKAHEAD past the choice, with the very same scores as the full one
    assert n < 16 and sel_cv.chosen + gm.LOOKAHEAD == sel_cv.k_values[-1]
    assert "fitted up to K" in sel_cv.rule and not sel_cv.warnings
    np.testing.assert_allclose(sel_cv.cv_score, sel_all.cv_score[:n], rtol=1e-12)
    full_choice = gm.forward_median_rule(sel_all.k_values, sel_all.cv_score)
    assert sel_cv.chosen == full_choice
    assert sel_all.chosen == int(sel_all.k_values[np.argmin(sel_all.bic)])
    # the score is a held-out density per m^2: recompute one fold independently
    assert sel_cv.cv_score.shape == (n, 6) and np.all(np.isfinite(sel_cv.cv_score))
    assert np.all((sel_cv.coverage >= 0) & (sel_cv.coverage <= 1))
    k = int(sel_cv.k_values[1])
    model, _ = tp.fit_tpgmm(times[1:], positions[1:], frames[1:],
                            FitOptions(k=k, time_alignment="raw"))
    world = tp.world_mixture(model, frames[0])
    t, x = times[0][::2], positions[0][::2]  # 50 Hz recorded, fitted at 25 Hz
    mu, sigma = gmr(world.weights, world.means, world.covariances, t)
    direct = np.mean([multivariate_normal(m, s).logpdf(xi) for m, s, xi in
                      zip(mu, sigma, x, strict=True)])
    assert sel_cv.cv_score[1, 0] == pytest.approx(direct, abs=0.05)


def test_layouts_with_other_gaps_are_refused():
    times, positions, frames = demos_on([layout()], 2, seed=7, duration=3.0)
    other = task_frames(layout(gaps=1))
    with pytest.raises(ValueError, match="demonstration 2"):
        tp.fit_tpgmm(times, positions, [frames[0], other], FitOptions(k=2))
    model, _ = tp.fit_tpgmm(times, positions, frames, FitOptions(k=2))
    with pytest.raises(ValueError, match=r"1 gap\(s\) instead of the model's 2"):
        tp.world_mixture(model, other)


def test_padded_ends_and_normalised_time_run_like_the_plain_fit():
    times, positions, frames = demos_on([layout()], 3, seed=8, duration=3.0)
    positions = [np.vstack([np.repeat(x[:1], 10, 0), x[10:]]) for x in positions]  # rest
    options = FitOptions(k=4, ends="pad", time_alignment="normalised")
    model, _ = tp.fit_tpgmm(times, positions, frames, options)
    plain = fit_demonstrations(times, positions, **PROFILE, options=options)
    assert model.t_end == pytest.approx(plain.t_end)
    assert model.ends is not None and model.ends.start_at_rest
    world = tp.world_mixture(model, frames[0])
    t = np.linspace(0.0, model.t_end, 7)
    mu_tp, _ = gmr(world.weights, world.means, world.covariances, t)
    mu_plain, _ = gmr(plain.gmm.weights, plain.gmm.means, plain.gmm.covariances, t)
    assert np.abs(mu_tp - mu_plain).max() < MU_TOL_M
    assert math.isfinite(float(np.sum(model.covariances)))

"""Task-parameterised GMM (issue 13; Calinon 2016, "A tutorial on task-parameterized
movement learning and retrieval"): fit over demonstrations on several layouts, reproduce on a
new one. Pure numpy.

Model. Each demonstration j was made on a layout with frames (A_p, b_p), p = 1..P
(:mod:`rlfd_cli.task.frames`). A sample (t, x) is seen in frame p as
X^(p) = (t, A_p^-1 (x - b_p)) (time is not transformed). Component k has a weight pi_k and,
per frame, a Gaussian N(mu_kp, Sigma_kp) over (t, y1, y2) in frame units.

Reproduction on a layout (A'_p, b'_p): each frame's Gaussian is mapped to the plane,
mu -> A~ mu + b~, Sigma -> A~ Sigma A~^T with A~ = blockdiag(1, A'_p), b~ = (0, b'_p)
(:func:`rlfd_cli.model.gaussian_product.linear_map`; the covariance, not the precision, is
mapped that way, which is right for the scaled, non-orthonormal gap frames), and the P
Gaussians of a component are fused by **log-linear pooling** with weights w_p = 1/P:
Lambda = sum_p w_p Lambda_p, mu = Lambda^-1 sum_p w_p Lambda_p mu_p. The result is a plain
(t, x1, x2) :class:`GaussianMixture`: GMR (eq. 3) and the TNVIC schedule as before.

Why pooling instead of the plain product (Calinon's eq. 5, w_p = 1): all frames see the same
samples, they are P views of one piece of evidence. With demonstrations on one layout every
frame's Gaussian maps to the same world Gaussian, and their plain product has covariance
Sigma / P: sigma(t) sqrt(P) too small, stiffness sqrt(P) too high (issue 13 section 2 would
fail). With weights summing to 1 the product of identical Gaussians is that Gaussian.

EM. To stay consistent with the pooled model, the E-step is tempered the same way,
log r_ik = log pi_k + sum_p w_p log N(X_i^(p) | mu_kp, Sigma_kp) + const, and the M-step is
the usual per-frame weighted mean and covariance. With one layout each X^(p) is an affine image
of the same (t, x), log N(X^(p) | image of mu, Sigma) = log N(x | mu, Sigma) + const, so the EM
is exactly the plain EM on (t, x) (up to the covariance floor and the starts). The EM runs on
each frame's standardised columns with the plain EM's floor (``gmm.REG_COVAR`` times each
column's variance, added in every M-step to every frame covariance): that is the product's
regularisation, every Lambda_p is finite, and it sits far below the demonstrated spread.

The EM is the one engine of :mod:`rlfd_cli.model.em` with P frames (the plain model is its
one-frame case): the same sufficient-statistics algebra, floor, batch of the fit on all
demonstrations and the leave-one-demonstration-out fits (two processes), seeds and sweep.
Its starts differ (:data:`TP_STARTS`: a component's samples are split, so all frames split
alike). With "dtw" alignment each held-out fold is fitted and scored on the times aligned
without its demonstration, as in the plain fit. Held-out scores go through the one batched
conditioning (:mod:`rlfd_cli.model.conditioning`), the K choice through
:func:`rlfd_cli.model.gmm.choose`. Under ``cv`` K is swept only until the rule is decided
(it looks LOOKAHEAD candidates ahead, so larger K cannot change its answer; the table then
ends there). K rules as for the plain model:

* ``cv``: each held-out demonstration is scored under the world mixture of *its own* layout
  (mean log N(x | mu(t), Sigma(t)) per sample, nats with positions in m);
* ``bic``: -2 log L + p log N, L the likelihood of the fit samples under the world mixture of
  their layouts, p = (K - 1) + K (2 + 7 P): per frame 2 position means, 2 time-position and
  3 position covariances; the time mean and variance are shared by all frames (time is the
  same column in every frame and the responsibilities are shared, so EM keeps them equal).
  With one layout that is P times the plain model's position parameters, so BIC prefers a
  smaller K than the plain fit would;
* ``fixed``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.model import em
from rlfd_cli.model import gmm as gm
from rlfd_cli.model.conditioning import conditional_logpdf
from rlfd_cli.model.frame_alignment import frame_features
from rlfd_cli.model.gaussian_product import linear_map, relevance_pooled
from rlfd_cli.model.gmm import GaussianMixture, KSelection
from rlfd_cli.model.pipeline import (
    BLEND_S,
    FitOptions,
    FitSamples,
    end_statistics,
    prepare_fit,
)
from rlfd_cli.model.schedule import CONTROL_PERIOD, EndAnchor, Schedule, build_schedule
from rlfd_cli.task.frames import TaskFrames, check_compatible, task_frames
from rlfd_cli.task.model import Task

#: How the frames' Gaussians are fused (stored with the model and shown to users).
POOLING_TEXT = ("log-linear pooling, weights 1/P: Lambda = mean_p Lambda_p, "
                "mu = Lambda^-1 mean_p Lambda_p mu_p, the mean with each frame's position "
                "covariance widened by (0.2 rad x distance from its origin)^2; tempered E-step "
                "with the same weights")
#: The fusion of models stored before the relevance-pooled mean (read back with lever 0).
LEGACY_POOLING_TEXT = ("log-linear pooling, weights 1/P: Lambda = mean_p Lambda_p, "
                       "mu = Lambda^-1 mean_p Lambda_p mu_p; tempered E-step with the same "
                       "weights")
#: rad: the angle error of a frame's pose relative to the rest of the task that the mean's
#: pooling allows for (:func:`rlfd_cli.model.gaussian_product.relevance_pooled`): about the
#: wall turn of the sample layouts (``rlfd layouts --rotate 10``, 0.17 rad). The held-out
#: offsets are flat from 0.2 to 1 rad (docs/method.md).
LEVER_RAD = 0.2


@dataclass(frozen=True)
class FrameEnds:
    """The demonstrations' mean start in the start frame and mean end in the goal frame
    (frame units, here m), and whether they all rest there: what
    :func:`rlfd_cli.model.pipeline.end_statistics` gives for the plain model, expressed so
    that it can be mapped to any layout (:func:`layout_anchor`)."""

    start_in_frame: NDArray[np.float64]
    end_in_frame: NDArray[np.float64]
    start_at_rest: bool
    end_at_rest: bool


@dataclass(frozen=True)
class TaskParameterisedGMM:
    """weights (K,); means (K, P, 3) and covariances (K, P, 3, 3) per frame, columns
    (t, y1, y2) in s and frame units; frame_names (P,) as :func:`task_frames` names them;
    t_end the demonstrated duration (s); ends the demonstrated ends in frames."""

    weights: NDArray[np.float64]
    means: NDArray[np.float64]
    covariances: NDArray[np.float64]
    frame_names: tuple[str, ...]
    t_end: float = float("nan")
    ends: FrameEnds | None = None
    lever_rad: float = LEVER_RAD  # the mean's pooling (POOLING_TEXT); 0: legacy models

    @property
    def n_components(self) -> int:
        return int(self.weights.shape[0])

    @property
    def n_frames(self) -> int:
        return len(self.frame_names)


# -- frames as affine maps of (t, x) -----------------------------------------------------------
def _time_blocks(frames: TaskFrames) -> tuple[NDArray, NDArray]:
    """A~ (P, 3, 3) = blockdiag(1, A_p) and b~ (P, 3) = (0, b_p)."""
    p = frames.n_frames
    big = np.zeros((p, 3, 3))
    big[:, 0, 0] = 1.0
    big[:, 1:, 1:] = frames.A
    off = np.zeros((p, 3))
    off[:, 1:] = frames.b
    return big, off


def world_gaussians(means: NDArray, covs: NDArray, frames: TaskFrames) -> tuple[NDArray, NDArray]:
    """Per-frame Gaussians (..., P, 3), (..., P, 3, 3) in frame units mapped to the plane of a
    layout, still per frame (before pooling)."""
    big, off = _time_blocks(frames)
    return linear_map(means, covs, big, off)


def world_mixture(model: TaskParameterisedGMM, frames: TaskFrames) -> GaussianMixture:
    """The (t, x1, x2) mixture of a layout: each component's frame Gaussians mapped through
    the layout's frames and pooled (module docstring). Raises ValueError for frames of
    another kind of layout (other gaps)."""
    check_compatible(model.frame_names, frames, "the layout")
    mu, sigma = world_gaussians(model.means, model.covariances, frames)
    mean, cov = relevance_pooled(mu, sigma, frames.b, model.lever_rad)
    return GaussianMixture(np.array(model.weights, dtype=float), mean, cov)


def reproduce_schedule(model: TaskParameterisedGMM, frames: TaskFrames, *, t_end: float,
                       f_max: float, k_max: float, tau: float, dt: float = CONTROL_PERIOD,
                       anchor: EndAnchor | None = None) -> Schedule:
    """The TNVIC schedule on a layout: :func:`world_mixture`, then
    :func:`rlfd_cli.model.schedule.build_schedule` (GMR on the control grid, eqs 6-11).
    For the plain model's "blend" ends pass ``anchor=layout_anchor(model, frames)``."""
    return build_schedule(world_mixture(model, frames), t_end=t_end, f_max=f_max,
                          k_max=k_max, tau=tau, dt=dt, anchor=anchor)


def layout_frames_of(model: TaskParameterisedGMM, task: Task, what: str) -> TaskFrames:
    """The frames of ``task``, refused (ValueError naming ``what``) unless they are the
    model's (same gaps in the same order)."""
    frames = task_frames(task)
    check_compatible(model.frame_names, frames, what)
    return frames


def mixture_on_task(model: TaskParameterisedGMM, task: Task, what: str) -> GaussianMixture:
    """:func:`world_mixture` on a task's frames (ValueError naming ``what`` for other gaps)."""
    return world_mixture(model, layout_frames_of(model, task, what))


def schedule_on_task(model: TaskParameterisedGMM, task: Task, limits: Any, *, ends: str,
                     blend_s: float, what: str) -> Schedule:
    """The schedule ``model`` gives on ``task`` with ``limits`` (f_max N, k_max N/m, tau s):
    the "blend" ends anchored on the layout (:func:`layout_anchor`). Raises ValueError
    (naming ``what``) when the task's frames are not the model's."""
    frames = layout_frames_of(model, task, what)
    anchor = layout_anchor(model, frames, blend_s) if ends == "blend" else None
    return reproduce_schedule(model, frames, t_end=model.t_end, f_max=limits.f_max,
                              k_max=limits.k_max, tau=limits.tau, dt=CONTROL_PERIOD,
                              anchor=anchor)


def frame_end_statistics(times: list[NDArray], positions: list[NDArray],
                         frames: list[TaskFrames]) -> FrameEnds:
    """Each demonstration's first position in its layout's start frame and last position in
    its goal frame, averaged (frame units), and the at-rest flags of ``end_statistics``."""
    plain = end_statistics(times, positions)
    starts = [f.to_frame(x[:1])[0, 0] for f, x in zip(frames, positions, strict=True)]
    ends = [f.to_frame(x[-1:])[-1, 0] for f, x in zip(frames, positions, strict=True)]
    return FrameEnds(np.mean(starts, axis=0), np.mean(ends, axis=0),
                     bool(plain["start_at_rest"]), bool(plain["end_at_rest"]))


def layout_anchor(model_or_ends: TaskParameterisedGMM | FrameEnds, frames: TaskFrames,
                  blend_s: float = BLEND_S) -> EndAnchor:
    """The :class:`EndAnchor` of a layout: the demonstrated mean start mapped through the
    layout's start frame (A_1 s + b_1) and the mean end through its goal frame. On the
    demonstrated layout this is ``end_statistics``' start and end means exactly; on a new
    layout it follows the new A and B (and the directions to the first and from the last
    gap)."""
    ends = model_or_ends.ends if isinstance(model_or_ends, TaskParameterisedGMM) \
        else model_or_ends
    if ends is None:
        raise ValueError("the model has no end statistics")
    start = frames.A[0] @ ends.start_in_frame + frames.b[0]
    end = frames.A[-1] @ ends.end_in_frame + frames.b[-1]
    return EndAnchor(start, end, float(blend_s), ends.start_at_rest, ends.end_at_rest)


# -- the EM: the one engine (:mod:`rlfd_cli.model.em`) with P frames ---------------------------
#: The task-parameterised starts: a component's samples are split (all frames split the same
#: samples), k-means++ only for the fit on all demonstrations (module docstring).
TP_STARTS = em.Starts(split="samples", kmeans_all=False)


def n_parameters(k: int, n_frames: int) -> int:
    """Free parameters of a K-component, P-frame model (module docstring): (K-1) + K(2 + 7P)."""
    return (k - 1) + k * (2 + 7 * n_frames)


def _physical(p: em.Params, b: int, centre: NDArray,
              scale: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Fit b of the batch in frame units: weights (K,), means (K, P, 3), covs (K, P, 3, 3);
    centre, scale (P, 3) each frame's standardisation."""
    means = p.means[b] * scale[None] + centre[None]
    covs = p.covs[b] * (scale[:, :, None] * scale[:, None, :])[None]
    return p.weights[b], means, covs


def _world_std(weights: NDArray, means: NDArray, covs: NDArray, frames: TaskFrames,
               centre: NDArray, scale: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """The world mixture of a layout in world-standardised units: weights (K,), means
    (K, 3), covariances (K, 3, 3)."""
    mean, cov = relevance_pooled(*world_gaussians(means, covs, frames), frames.b, LEVER_RAD)
    return weights, (mean - centre) / scale, cov / np.outer(scale, scale)[None]


def _log_density(mixture: tuple[NDArray, NDArray, NDArray], z: NDArray) -> NDArray:
    """log p(z) (N,) under a (t, x1, x2) mixture in standardised units (one identity frame
    of the engine)."""
    weights, means, covs = mixture
    p = em.Params(weights[None], means[None, :, None], covs[None, :, None])
    lp = em.log_components(em.joint_features(z[None]), p)[0]
    top = lp.max(axis=0)
    return top + np.log(np.exp(lp - top).sum(axis=0))


# -- fitting -----------------------------------------------------------------------------------
def _frame_samples(samples: NDArray, demo_of: NDArray, frames: list[TaskFrames]) -> NDArray:
    """Rows (t, x1, x2) (N, 3) of the demonstrations -> (P, N, 3) in each one's frames."""
    p = frames[0].n_frames
    out = np.empty((p, samples.shape[0], 3))
    out[:, :, 0] = samples[:, 0]
    for j, f in enumerate(frames):
        mine = demo_of == j
        out[:, mine, 1:] = f.to_frame(samples[mine, 1:])
    return out


def one_layout(frames: list[TaskFrames]) -> bool:
    """Whether every demonstration was made on the same layout (frames equal to 1e-12 m)."""
    return all(np.allclose(f.A, frames[0].A, rtol=0, atol=1e-12)
               and np.allclose(f.b, frames[0].b, rtol=0, atol=1e-12) for f in frames[1:])


def prepare_tp_fit(times: list[NDArray], positions: list[NDArray], frames: list[TaskFrames],
                   options: FitOptions) -> FitSamples:
    """``prepare_fit`` for demonstrations on the layouts ``frames`` (one per demonstration):
    on one layout the same as the plain fit; on several, the time alignment compares each
    sample in the frames of its own layout (:mod:`rlfd_cli.model.frame_alignment`)."""
    features = None if one_layout(frames) else [
        frame_features(x, f) for x, f in zip(positions, frames, strict=True)]
    return prepare_fit(times, positions, options, align_on=features)


def from_world(gmm: GaussianMixture, frames: TaskFrames) -> tuple[NDArray, NDArray]:
    """A (t, x1, x2) mixture expressed in each frame of one layout: means (K, P, 3) and
    covariances (K, P, 3, 3), y = A~^-1 (x - b~) (the inverse of :func:`world_gaussians`)."""
    big, off = _time_blocks(frames)
    inv = np.linalg.inv(big)  # (P, 3, 3)
    means = np.broadcast_to(gmm.means[:, None, :], (gmm.n_components, frames.n_frames, 3))
    covs = np.broadcast_to(gmm.covariances[:, None], (gmm.n_components, frames.n_frames, 3, 3))
    return linear_map(means, covs, inv, -np.einsum("pij,pj->pi", inv, off))


def _one_layout_fit(prepared: FitSamples, k_values: NDArray, options: FitOptions,
                    frames: TaskFrames, positions: list[NDArray],
                    ) -> tuple[TaskParameterisedGMM, KSelection]:
    """Demonstrations on one layout: every frame is a fixed affine map of the same samples,
    so the tempered likelihood is the plain GMM's likelihood (times the maps' constant
    Jacobian) and its maximum is the plain fit's, expressed in each frame. Fit it with the
    plain EM and K rule (:func:`rlfd_cli.model.gmm.select_k`, the same starts, samples and
    fold alignments as ``rlfd fit``): the reproduction on that layout is then the plain model
    up to round-off (pooling P identical Gaussians gives that Gaussian), for every K and
    seed, rather than only when two different EM runs happen to reach the same optimum."""
    gmm, selection = gm.select_k(prepared.samples, k_values, groups=prepared.groups,
                                 scored=prepared.scored, rule=options.k_rule,
                                 seed=options.seed, rate_hz=options.fit_rate_hz,
                                 fixed=options.k, fold_samples=prepared.fold_samples)
    means, covs = from_world(gmm, frames)
    rule = (f"task-parameterised ({frames.n_frames} frames), every demonstration on one "
            f"layout: the plain GMM in each frame; {selection.rule}")
    selection = dataclasses.replace(selection, rule=rule)
    aligned = prepared.aligned
    model = TaskParameterisedGMM(np.array(gmm.weights, dtype=float), np.array(means),
                                 np.array(covs), tuple(frames.names), float(prepared.t_end),
                                 frame_end_statistics(aligned, positions,
                                                      [frames] * len(aligned)))
    return model, selection


def _fit_data(fit_sets: list[NDArray], demo_of: NDArray, frames: list[TaskFrames],
              ) -> tuple[em.Data, NDArray, NDArray]:
    """The engine's data for the sample sets (N, 3) of the batch (one shared set, or one per
    fit: the held-out folds' own time alignment), standardised per frame by the first set
    (the fit on all demonstrations); and that standardisation, centre and scale (P, 3)."""
    in_frames = [_frame_samples(f, demo_of, frames) for f in fit_sets]  # each (P, N, 3)
    centre = in_frames[0].mean(axis=1)
    scale = in_frames[0].std(axis=1)
    scale = np.where(scale > 0, scale, 1.0)
    z = np.stack([(y - centre[:, None]) / scale[:, None] for y in in_frames])  # (S, P, N, 3)
    n_frames = frames[0].n_frames
    # Joint coordinates for seeding and splits: time once, each frame's position with
    # sqrt(w_p), so squared distances are the tempered E-step's sum over frames.
    root = math.sqrt(1.0 / n_frames)
    zc = np.concatenate([z[:, 0, :, :1]] + [root * z[:, j, :, 1:] for j in range(n_frames)],
                        axis=-1)  # (S, N, C)
    phis = em.joint_features(z)  # (S, N, J)
    if len(fit_sets) == 1:
        phis, zc = phis[0], zc[0]
    return em.Data(phis, zc, n_frames, 3, TP_STARTS), centre, scale


def fit_tpgmm(times: list[NDArray], positions: list[NDArray], frames: list[TaskFrames],
              options: FitOptions, *, prepared: FitSamples | None = None,
              ) -> tuple[TaskParameterisedGMM, KSelection]:
    """Fit the task-parameterised GMM and choose K as ``fit_demonstrations`` does.

    times[j] (N_j,) s and positions[j] (N_j, 2) m of demonstration j, frames[j] the frames of
    the layout it was made on (all with the same names). The same time alignment, fit
    decimation (``options.fit_rate_hz``), rest padding for ``ends="pad"``, candidate K and
    rule (``cv`` / ``bic`` / fixed ``k``) as the plain fit; with "dtw" every held-out fold is
    fitted and scored on the times as aligned without its demonstration (as the plain fit).
    Returns the model (with t_end and the ends in frames) and the K table; under ``cv`` the
    table's k_values, bic, cv_score, ... end at the last K fitted (the choice + LOOKAHEAD,
    said in ``rule``). Scores: ``cv_score`` in nats per sample with positions in m (as the
    plain fit); ``train_loglik`` per sample in world-standardised units (as the plain fit's).
    ``prepared``: what :func:`prepare_tp_fit` gave, when the caller has it already (the
    alignment then runs once).
    """
    if not (len(times) == len(positions) == len(frames)) or not times:
        raise ValueError("times, positions and frames must be non-empty lists of one length")
    for j, f in enumerate(frames[1:], start=2):
        check_compatible(frames[0], f, f"the layout of demonstration {j}")
    if options.k_rule not in gm.K_RULES:
        raise ValueError(f"unknown K rule {options.k_rule!r}")
    if prepared is None:
        prepared = prepare_tp_fit(times, positions, frames, options)
    samples, demo_of, scored = prepared.samples, prepared.groups, prepared.scored
    k_values = np.asarray(prepared.k_values, dtype=np.int64)
    n_frames = frames[0].n_frames
    if one_layout(frames):
        return _one_layout_fit(prepared, k_values, options, frames[0], positions)

    n = samples.shape[0]
    n_groups = len(times)
    with_cv = n_groups >= 2
    folds = prepared.fold_samples if with_cv and prepared.fold_samples is not None else None
    fit_sets = [samples] + (list(folds) if folds is not None else [])
    data, centre, scale = _fit_data(fit_sets, demo_of, frames)
    weights = [np.ones(n)]
    if with_cv:
        weights += [(demo_of != g).astype(float) for g in range(n_groups)]
    w = np.array(weights)
    hi_k = int(k_values[-1])

    # Scores in the plane, each sample under the world mixture of its own layout; a held-out
    # demonstration at its times as its fold aligned them.
    world_centre, world_scale = samples.mean(axis=0), samples.std(axis=0)
    world_scale = np.where(world_scale > 0, world_scale, 1.0)
    zw = (samples - world_centre) / world_scale
    zw_fold = [(f - world_centre) / world_scale for f in folds] if folds is not None \
        else [zw] * n_groups
    log_area = float(np.log(world_scale[1:]).sum())
    mine = [demo_of == g for g in range(n_groups)]
    rows: dict[int, tuple[float, NDArray, NDArray]] = {}  # K -> train ll, cv, coverage

    def score(p: em.Params) -> tuple[float, NDArray, NDArray]:
        full = _physical(p, 0, centre, scale)
        total = 0.0
        cv_k, cover_k = np.full(n_groups, np.nan), np.full(n_groups, np.nan)
        for g in range(n_groups):
            total += float(_log_density(_world_std(*full, frames[g], world_centre,
                                                   world_scale), zw[mine[g]]).sum())
            if with_cv:
                held = _world_std(*_physical(p, g + 1, centre, scale), frames[g],
                                  world_centre, world_scale)
                logpdf, maha = conditional_logpdf(*held, zw_fold[g][mine[g] & scored])
                cv_k[g] = float(logpdf[0].mean()) - log_area
                cover_k[g] = float(np.mean(maha[0] <= gm.BAND_MAHA2))
        return total / n, cv_k, cover_k

    use_cv = options.k is None and options.k_rule == "cv" and with_cv

    def decided(fits: list[tuple[em.Params, NDArray]]) -> bool:
        """Score the new K; with the cv rule, whether the scores so far decide it (the
        forward rule looks LOOKAHEAD candidates ahead only, so later K cannot change it; a
        choice at the top goes on to K = top + LOOKAHEAD, which decides only the warning)."""
        for k in range(int(k_values[0]), len(fits) + 1):
            if k not in rows:
                rows[k] = score(fits[k - 1][0])
        if not use_cv:
            return False
        done = k_values[k_values <= len(fits)]
        cv = np.array([rows[int(k)][1] for k in done])
        j = int(np.flatnonzero(done == gm.forward_median_rule(done, cv))[0])
        if done.size == k_values.size:
            return j < done.size - 1 or len(fits) >= hi_k + gm.LOOKAHEAD
        return j + gm.LOOKAHEAD <= done.size - 1

    first = min(hi_k, int(k_values[0]) + gm.LOOKAHEAD) if use_cv else hi_k
    stops = list(range(first, hi_k + 1 + gm.LOOKAHEAD)) if use_cv else [hi_k]
    workers = em.default_workers(w, hi_k, n_frames)
    fits = em.sweep(data, w, options.seed, workers, stops, decided)
    swept = k_values[k_values <= len(fits)]
    train_ll = np.array([rows[int(k)][0] for k in swept])
    bic = np.array([gm.bic_value(float(ll), n, int(k), n_params=n_parameters(int(k), n_frames))
                    for ll, k in zip(train_ll, swept, strict=True)])
    cv_score = coverage = beyond = None
    if with_cv:
        cv_score = np.array([rows[int(k)][1] for k in swept])
        coverage = np.array([rows[int(k)][2] for k in swept])
        if len(fits) > hi_k:
            beyond = np.array([rows[k][1] for k in range(hi_k + 1, len(fits) + 1)])
    selection = gm.choose(swept, bic, train_ll, cv_score, coverage, rule=options.k_rule,
                          fixed=options.k, n_groups=n_groups, rate_hz=options.fit_rate_hz,
                          hi=hi_k, prefix=f"task-parameterised ({n_frames} frames); ",
                          stopped=swept.size < k_values.size, beyond=beyond)
    weights_k, means_k, covs_k = _physical(fits[selection.chosen - 1][0], 0, centre, scale)
    model = TaskParameterisedGMM(
        np.array(weights_k, dtype=float), means_k, covs_k, tuple(frames[0].names),
        float(prepared.t_end), frame_end_statistics(prepared.aligned, positions, frames))
    return model, selection

"""Every model kind passes the same checks (as scikit-learn's check_estimator does).

For each kind in :data:`rlfd_cli.model.interface.MODEL_KINDS`: it satisfies the
:class:`TrajectoryModel` protocol; a fit is deterministic given the seed; conditioning has the
documented shapes, a symmetric positive-definite covariance and, for one component built by
hand, equals the closed-form Gaussian conditional (Schur complement, written out here); the
mean reproduces the demonstrations' mean; the schedule is finite and within the limits;
``describe`` is JSON-ready and names the kind; and a kind that is layout-dependent follows a
moved layout while one that is not keeps its schedule.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from rlfd_cli.model.gmm import GaussianMixture
from rlfd_cli.model.interface import (
    MODEL_KINDS,
    PlainModel,
    TaskParameterisedModel,
    TrajectoryModel,
)
from rlfd_cli.model.pipeline import FitOptions
from rlfd_cli.model.tpgmm import FrameEnds, TaskParameterisedGMM, from_world
from rlfd_cli.task.frames import task_frames
from test_task_frames import layout
from test_tpgmm import demos_on


class Limits:
    f_max, k_max, tau = 10.0, 1800.0, 0.15


#: Over raw time: every demonstration here has the same timing (minimum jerk, 6 s), so the
#: alignment (tested in test_alignment*.py) is not what these checks are about.
OPTIONS = FitOptions(k_range=(1, 8), seed=3, time_alignment="raw")
#: sd (m) of the demonstrations' random lateral offsets at each gap.
LATERAL = 0.001
KINDS = sorted(MODEL_KINDS)
HOME = layout()
MOVED = layout(angle_d=25.0, shift_d=(0.015, -0.01))


def training(kind: str):
    """Demonstrations for a kind: the plain model on one layout, the task-parameterised one
    on two (its frames need more than one layout to learn anything a plain model cannot)."""
    tasks = [HOME] if kind == "plain" else [HOME, MOVED]
    times, positions, frames = demos_on(tasks, 3 if kind == "plain" else 2, seed=4,
                                        lateral=LATERAL)
    return times, positions, frames


_FITS: dict[tuple[str, int], tuple] = {}


def fitted(kind: str, seed: int = 3):
    key = (kind, seed)
    if key not in _FITS:
        times, positions, frames = training(kind)
        options = dataclasses.replace(OPTIONS, seed=seed)
        model, selection = MODEL_KINDS[kind].fit(times, positions, frames, options, Limits)
        if kind != "plain":  # reproduced on the session's layout when asked for None
            model = TaskParameterisedModel(model.tp, model.ends, model.blend_s, None, HOME)
        _FITS[key] = (model, selection, times, positions)
    return _FITS[key]


def one_component(kind: str, mean: np.ndarray, cov: np.ndarray) -> TrajectoryModel:
    """A model of the kind whose mixture on HOME is the one Gaussian N(mean, cov)."""
    gmm = GaussianMixture(np.array([1.0]), mean[None], cov[None])
    if kind == "plain":
        return PlainModel(gmm)
    frames = task_frames(HOME)
    means, covs = from_world(gmm, frames)
    ends = FrameEnds(np.zeros(2), np.zeros(2), False, False)
    tp = TaskParameterisedGMM(np.array([1.0]), np.array(means), np.array(covs),
                              tuple(frames.names), 6.0, ends)
    return TaskParameterisedModel(tp, "none", 0.5, None, HOME)


@pytest.mark.parametrize("kind", KINDS)
def test_satisfies_the_protocol_and_describes_itself(kind):
    model = fitted(kind)[0]
    assert isinstance(model, TrajectoryModel)
    doc = model.describe()
    assert doc["kind"] == kind == model.kind
    json.dumps(doc)
    assert (doc["frames"] is None) == (model.frame_names is None)


@pytest.mark.parametrize("kind", KINDS)
def test_fit_is_deterministic_given_the_seed(kind):
    times, positions, frames = training(kind)
    options = dataclasses.replace(OPTIONS, seed=11)
    a, sel_a = MODEL_KINDS[kind].fit(times, positions, frames, options, Limits)
    b, sel_b = MODEL_KINDS[kind].fit(times, positions, frames, options, Limits)
    assert sel_a.chosen == sel_b.chosen
    ga, gb = a.mixture_on(HOME), b.mixture_on(HOME)
    np.testing.assert_array_equal(ga.weights, gb.weights)
    np.testing.assert_array_equal(ga.means, gb.means)
    np.testing.assert_array_equal(ga.covariances, gb.covariances)


@pytest.mark.parametrize("kind", KINDS)
def test_conditioning_shapes_and_positive_definite_covariance(kind):
    model = fitted(kind)[0]
    t = np.linspace(-0.5, 6.5, 301)
    mu, sigma = model.condition(t)
    assert mu.shape == (301, 2) and sigma.shape == (301, 2, 2)
    assert np.isfinite(mu).all() and np.isfinite(sigma).all()
    np.testing.assert_allclose(sigma, np.swapaxes(sigma, 1, 2), rtol=0, atol=1e-18)
    assert (np.linalg.eigvalsh(sigma) > 0).all()
    g = model.mixture_on(None)
    assert np.isclose(g.weights.sum(), 1.0) and (g.weights > 0).all()
    assert (np.linalg.eigvalsh(g.covariances) > 0).all()
    # A single time gives the same as that row of a batch.
    mu1, sigma1 = model.condition(t[123:124])
    np.testing.assert_allclose(mu1[0], mu[123], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(sigma1[0], sigma[123], rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("kind", KINDS)
def test_one_component_conditions_as_the_gaussian_closed_form(kind):
    mean = np.array([3.0, 0.12, 0.31])
    root = np.array([[0.9, 0.0, 0.0], [0.004, 0.003, 0.0], [-0.006, 0.001, 0.002]])
    cov = root @ root.T
    model = one_component(kind, mean, cov)
    t = np.array([0.0, 1.7, 3.0, 5.2])
    mu, sigma = model.condition(t)
    # x | t of N(mean, cov), by hand: mu_x + S_xt / S_tt (t - mu_t), S_xx - S_xt S_tx / S_tt.
    s_tt, s_xt = cov[0, 0], cov[1:, 0]
    want_mu = mean[1:] + np.outer(t - mean[0], s_xt / s_tt)
    want_sigma = cov[1:, 1:] - np.outer(s_xt, s_xt) / s_tt
    np.testing.assert_allclose(mu, want_mu, rtol=0, atol=1e-12)
    for s in sigma:
        np.testing.assert_allclose(s, want_sigma, rtol=1e-8, atol=1e-15)


@pytest.mark.parametrize("kind", KINDS)
def test_mean_reproduces_the_demonstrations_mean(kind):
    model, _, times, positions = fitted(kind)
    # The demonstrations on HOME share its timing (minimum jerk, 6 s): their mean at the
    # same time against mu(t), over the movement.
    home = positions[: (3 if kind == "plain" else 2)]
    t = times[0]
    inner = (t > 0.3) & (t < 5.7)
    mean = np.mean(home, axis=0)[inner]
    mu, _ = model.condition(t[inner], HOME)
    rms = float(np.sqrt(np.mean(np.sum((mu - mean) ** 2, axis=1))))
    # m: a sixth of the narrowest opening (25 mm); measured 2.0 mm (plain) and 2.6 mm
    # (task-parameterised, which also fits the other layout); one component is 40 mm off.
    assert rms < 4e-3, rms


@pytest.mark.parametrize("kind", KINDS)
def test_schedule_is_finite_within_limits_and_follows_a_moved_layout_if_it_can(kind):
    model = fitted(kind)[0]
    here = model.schedule_on(HOME, Limits)
    for k in (here.k_t, here.k_n):
        assert np.isfinite(k).all() and (k >= 0).all() and (k <= Limits.k_max + 1e-9).all()
    moved = model.schedule_on(MOVED, Limits)
    same = here.mu.shape == moved.mu.shape and np.allclose(here.mu, moved.mu)
    assert same != model.layout_dependent

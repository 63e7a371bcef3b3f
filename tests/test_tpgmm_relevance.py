"""The task-parameterised mean on a layout unlike the demonstrated ones (issue 18 item 6).

The relevance-pooled mean (:func:`rlfd_cli.model.gaussian_product.relevance_pooled`) against
a hand computation and its invariants, and the class it fixes: training layouts that never
vary one relation of the task (here gap C's distance from gap D's wall) make D's frame
confidently wrong at C on a layout that does; the mean then still passes C's centre.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rlfd_cli.model import tpgmm as tp
from rlfd_cli.model.gaussian_product import REACH_SIGMAS, pooled_product, relevance_pooled
from rlfd_cli.model.pipeline import FitOptions
from rlfd_cli.task.frames import task_frames
from test_task_frames import layout
from test_tpgmm import PROFILE, crossing, demos_on, moved_layouts


def _diag(*values: float) -> np.ndarray:
    return np.diag(np.asarray(values, dtype=float))


def test_mean_against_a_hand_computation_and_the_covariance_unchanged():
    s, lever = 0.002, 0.2  # m position sd of both frames, rad
    origins = np.array([[0.0, 0.0], [0.1, 0.0]])
    means = np.array([[1.0, 0.0, 0.0], [1.0, 0.004, 0.0]])  # frame 2's mean is 96 mm away
    covs = np.stack([_diag(0.1, s * s, s * s)] * 2)
    mean, cov = relevance_pooled(means, covs, origins, lever)
    r2 = max(np.hypot(0.004 - 0.1, 0.0) - REACH_SIGMAS * s, 0.0)  # frame 1: r = 0
    w1, w2 = 1 / s**2, 1 / (s**2 + (lever * r2) ** 2)  # precisions along x1 (diagonal)
    assert mean[1] == pytest.approx((w1 * 0.0 + w2 * 0.004) / (w1 + w2), rel=1e-9)
    assert mean[0] == pytest.approx(1.0) and mean[2] == pytest.approx(0.0, abs=1e-15)
    plain_mean, plain_cov = pooled_product(means, covs)
    np.testing.assert_allclose(cov, plain_cov, rtol=1e-12)
    assert plain_mean[1] == pytest.approx(0.002)  # equal weights without the lever
    np.testing.assert_allclose(relevance_pooled(means, covs, origins, 0.0)[0], plain_mean)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 2.0), st.lists(st.floats(-0.3, 0.3), min_size=6, max_size=6),
       st.floats(1e-4, 1e-2))
def test_frames_that_agree_give_their_common_mean_for_any_lever(lever, coords, sd):
    origins = np.array(coords).reshape(3, 2)
    mean0 = np.array([2.0, 0.11, -0.05])
    rng = np.random.default_rng(int(1e6 * sd))
    covs = []
    for _ in range(3):  # different covariances, the same mean (one layout seen three ways)
        a = rng.normal(size=(3, 3)) * np.array([0.3, sd, sd])[:, None]
        covs.append(a @ a.T + _diag(0.01, sd * sd, sd * sd))
    means = np.stack([mean0] * 3)
    mean, cov = relevance_pooled(means, np.stack(covs), origins, lever)
    np.testing.assert_allclose(mean, mean0, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(cov, pooled_product(means, np.stack(covs))[1], rtol=1e-12)


@pytest.mark.slow
def test_the_mean_passes_c_on_a_layout_that_moves_what_training_kept_fixed():
    # training: D moved along its own wall only, so C stays 60 mm before D's wall line in
    # every demonstration; the new layouts move D across its wall (C's distance changes)
    times, positions, frames = demos_on(moved_layouts(), 4, seed=3)
    model, _ = tp.fit_tpgmm(times, positions, frames, FitOptions(k=6))
    assert model.lever_rad == tp.LEVER_RAD
    legacy = dataclasses.replace(model, lever_rad=0.0)
    for shift in ((0.0, 0.03), (0.0, -0.03), (0.0, 0.02)):
        new = layout(shift_d=shift)
        f = task_frames(new)
        miss = {}
        for name, m in (("now", model), ("legacy", legacy)):
            mu = tp.reproduce_schedule(m, f, t_end=m.t_end, **PROFILE,
                                       anchor=tp.layout_anchor(m, f)).mu
            miss[name] = [float(np.linalg.norm(crossing(mu, g) - g.centre_array))
                          for g in new.gaps]
        assert miss["legacy"][0] > 0.006  # the class: D's frame pulls the pass off C
        assert miss["now"][0] < 0.0025, (shift, miss)
        assert miss["now"][1] <= miss["legacy"][1] + 0.0005, (shift, miss)  # D not worse

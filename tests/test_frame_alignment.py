"""Time alignment of demonstrations made on several layouts compares each sample in the frames
of its own layout (rlfd_cli.model.frame_alignment): hand-computed features, equivariance
under a rigid motion of the whole layout, and, on simulated demonstrations of three sample
layouts, each gap crossed at one canonical time (world positions miss it by ~1 s)."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from rlfd_cli.files.task import load_task
from rlfd_cli.geometry import to_gap_frame
from rlfd_cli.model.frame_alignment import RELEVANCE_M, frame_features
from rlfd_cli.model.pipeline import FitOptions, prepare_fit
from rlfd_cli.model.tpgmm import prepare_tp_fit
from rlfd_cli.sim.scenarios import simulate_demonstration
from rlfd_cli.task.frames import TaskFrames, task_frames

ROOT = Path(__file__).resolve().parents[1]
EYE = np.eye(2)


def two_frames(gap: float = 0.04) -> TaskFrames:
    return TaskFrames(("a", "b"), np.array([EYE, EYE]), np.array([[0.0, 0.0], [gap, 0.0]]))


def test_midway_between_two_frames_each_has_half_the_weight():
    f = frame_features(np.array([[0.02, 0.0]]), two_frames())
    np.testing.assert_allclose(f, [[np.sqrt(0.5) * 0.02, 0.0, -np.sqrt(0.5) * 0.02, 0.0]])


def test_at_a_frames_origin_the_other_has_the_gaussian_weight_of_its_distance():
    # r_b = 2 L from b's origin: relevance exp(-4 / 2) against 1 at a's origin.
    frames = two_frames(2 * RELEVANCE_M)
    f = frame_features(np.array([[0.0, 0.0]]), frames)
    w_b = np.exp(-2.0) / (1.0 + np.exp(-2.0))
    np.testing.assert_allclose(f, [[0.0, 0.0, -np.sqrt(w_b) * 2 * RELEVANCE_M, 0.0]])


def test_far_from_every_frame_the_nearest_still_decides_without_underflow():
    # 1 m from a, 1.04 m from b: exp(-r^2 / 2 L^2) underflows for both; the weights are
    # their ratio, exp(-(1.04^2 - 1) / 2 L^2) = exp(-25.5) ~ 8e-12 for b.
    f = frame_features(np.array([[-1.0, 0.0]]), two_frames())
    assert np.isfinite(f).all()
    np.testing.assert_allclose(f[0, :2], [-1.0, 0.0], rtol=1e-10)


def test_one_frame_preserves_distances_and_scaled_axes_count_as_unit_axes():
    turn = np.array([[0.0, -1.0], [1.0, 0.0]])  # 90 degrees
    one = TaskFrames(("a",), np.array([turn * np.array([1.0, 0.025])]), np.array([[0.1, 0.2]]))
    x = np.random.default_rng(0).uniform(0, 0.3, (20, 2))
    f = frame_features(x, one)
    np.testing.assert_allclose(f, (x - [0.1, 0.2]) @ turn, atol=1e-15)
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    np.testing.assert_allclose(np.linalg.norm(f[:, None] - f[None], axis=2), d, atol=1e-15)


def _layout(name: str):
    return load_task(ROOT / "sample_data" / "layouts" / f"{name}.yaml").task


def test_a_rigidly_moved_layout_and_demonstration_give_the_same_features():
    task = _layout("two-gaps-v03")
    frames = task_frames(task)
    angle = 0.4
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    shift = np.array([0.05, -0.02])
    moved = TaskFrames(frames.names, np.einsum("ij,pjk->pik", rot, frames.A),
                       frames.b @ rot.T + shift)
    x = simulate_demonstration(task, 0, 0).position[::50]
    np.testing.assert_allclose(frame_features(x @ rot.T + shift, moved),
                               frame_features(x, frames), atol=1e-12)


LAYOUTS = ("two-gaps-v01", "two-gaps-v03", "two-gaps-v08")


@cache
def _demos():
    times, positions, tasks = [], [], []
    for name in LAYOUTS:
        task = _layout(name)
        for index in range(3):
            log = simulate_demonstration(task, 0, index)
            times.append(log.t - log.t[0])
            positions.append(log.position)
            tasks.append(task)
    return times, positions, tasks


def _crossings(aligned, positions, tasks) -> np.ndarray:
    """(demonstrations, gaps): the canonical time of each demonstration's first crossing of
    each gap's wall line."""
    out = []
    for tau, x, task in zip(aligned, positions, tasks, strict=True):
        row = []
        for gap in task.gaps:
            n = to_gap_frame(x, gap)[:, 1]
            row.append(tau[np.flatnonzero(np.sign(n[:-1]) != np.sign(n[1:]))[0]])
        out.append(row)
    return np.array(out)


@pytest.mark.slow  # nine simulated demonstrations and two batched DBA alignments with folds
def test_demonstrations_on_three_layouts_cross_each_gap_at_one_canonical_time():
    times, positions, tasks = _demos()
    options = FitOptions()
    frames = [task_frames(t) for t in tasks]
    in_frames = prepare_tp_fit(times, positions, frames, options)
    in_world = prepare_fit(times, positions, options)
    spread_frames = np.ptp(_crossings(in_frames.aligned, positions, tasks), axis=0)
    spread_world = np.ptp(_crossings(in_world.aligned, positions, tasks), axis=0)
    # In their own times the demonstrations cross C within 0.4 s and D within 0.8 s.
    assert (spread_frames <= 0.1).all(), spread_frames
    assert (spread_world >= 0.5).all(), spread_world  # what the frames are for
    # The held-out folds are aligned the same way (each fold's samples on its own warps).
    assert in_frames.fold_samples is not None and len(in_frames.fold_samples) == 9


def test_on_one_layout_the_tp_alignment_is_the_plain_one():
    task = _layout("two-gaps-v03")
    logs = [simulate_demonstration(task, 1, i) for i in range(2)]
    times = [log.t - log.t[0] for log in logs]
    positions = [log.position for log in logs]
    options = FitOptions()
    tp = prepare_tp_fit(times, positions, [task_frames(task)] * 2, options)
    plain = prepare_fit(times, positions, options)
    for a, b in zip(tp.aligned, plain.aligned, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(tp.samples, plain.samples)

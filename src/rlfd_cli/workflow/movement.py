"""The metrics of one trial or run as the report, history and ``rlfd export`` compute them
(:func:`rlfd_cli.metrics.trajectory_metrics`, against the task's A and B and the model's
schedule): one owner, so the three agree."""

from __future__ import annotations

import numpy as np

from rlfd_cli.files.records import StoredModel
from rlfd_cli.metrics import GOAL_RADIUS_M, trajectory_metrics
from rlfd_cli.task.model import Task


def movement_metrics(t: np.ndarray, position: np.ndarray, force: np.ndarray | None,
                     task: Task | None, model: StoredModel | None, k_t=None,
                     k_n=None) -> dict:
    """Every metric of one trial or run (metrics.trajectory_metrics) as the report and
    ``rlfd export`` compute it: from A to B of ``task`` (else its first and last sample),
    the movement ending in B's goal tolerance (else within GOAL_RADIUS_M, 10 mm, of the
    last sample), against ``model``'s schedule when given; {} for fewer than 2 samples."""
    if t.shape[0] < 2:
        return {}
    start = np.asarray(task.start) if task else position[0]
    goal = np.asarray(task.goal.position) if task else position[-1]
    radius = task.goal.tolerance if task else GOAL_RADIUS_M
    schedule = model.schedule if model else None
    return trajectory_metrics(
        t - t[0], position, force, start=start, goal=goal,
        grid_t=None if schedule is None else schedule.t,
        mu=None if schedule is None else schedule.mu,
        sigma=None if schedule is None else schedule.sigma, k_t=k_t, k_n=k_n,
        goal_radius=radius)

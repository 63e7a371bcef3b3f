"""What the report draws of a run, computed once when the run is read (so a report's memory
does not grow with full-rate copies): series thinned for drawing, and where each collision
began. Pure numpy over the geometry; the pages (rlfd_cli.report) only draw it."""

from __future__ import annotations

import numpy as np

from rlfd_cli.geometry import wall_contact
from rlfd_cli.task.model import Task

#: 1 kHz trajectories are drawn thinned to this many points: the same picture, faster.
MAX_LINE_POINTS = 1500


def thin(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """Every k-th row of each array (same k) so that at most MAX_LINE_POINTS remain, keeping
    the last row: for drawing only."""
    n = arrays[0].shape[0]
    step = max(1, -(-n // MAX_LINE_POINTS))
    idx = np.r_[np.arange(0, n, step), n - 1] if n else np.arange(0)
    return tuple(a[idx] for a in arrays)


def collision_points(path: np.ndarray, task: Task | None) -> np.ndarray:
    """Where each collision episode began (m, shape (k, 2)): the first sample in contact
    with a wall, or the start of a step through one (see rlfd_cli.geometry)."""
    if task is None or path.shape[0] < 2:
        return np.empty((0, 2))
    found: list[np.ndarray] = []
    for gap in task.gaps:
        touching, steps = wall_contact(path, gap, task.handle_radius)
        flag = touching.copy()
        flag[:-1] |= steps
        starts = np.flatnonzero(flag & ~np.r_[False, flag[:-1]])
        found.extend(path[i] for i in starts)
    return np.array(found).reshape(-1, 2)

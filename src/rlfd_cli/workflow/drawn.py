"""What the report draws of a run, computed once when the run is read (so a report's memory
does not grow with full-rate copies): series thinned for drawing, and where each collision
began. Pure numpy over the geometry; the pages (rlfd_cli.report) only draw it."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rlfd_cli.geometry import collision_starts
from rlfd_cli.task.model import Task

#: 1 kHz trajectories are drawn thinned to this many points: the same picture, faster.
MAX_LINE_POINTS = 1500


def thin(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """Every k-th row of each array (same k) so that at most MAX_LINE_POINTS remain, and the
    last row once (not twice when it is a k-th row: a repeated time makes a derivative of
    the drawn series infinite): for drawing only."""
    n = arrays[0].shape[0]
    step = max(1, -(-n // MAX_LINE_POINTS))
    idx = np.arange(0, n, step)
    if n and idx[-1] != n - 1:
        idx = np.r_[idx, n - 1]
    return tuple(a[idx] for a in arrays)


def collision_points(path: np.ndarray, task: Task | None) -> np.ndarray:
    """Where each collision episode began (m, shape (k, 2)): the first sample in contact
    with a wall, or the start of a step through one, one per collision the outcome counts
    (rlfd_cli.geometry.collision_starts, with the task's reach)."""
    if task is None or path.shape[0] < 2:
        return np.empty((0, 2))
    found = [path[collision_starts(path, gap, task.reach)] for gap in task.gaps]
    return np.concatenate(found).reshape(-1, 2)


def median_index(values: Sequence[float | None]) -> int | None:
    """Index of the median of the finite values (the lower one for an even count)."""
    finite = [(v, i) for i, v in enumerate(values) if v is not None and np.isfinite(v)]
    if not finite:
        return None
    finite.sort()
    return finite[(len(finite) - 1) // 2][1]


#: Fig. 9 draws at most this many runs' paths, forces and velocities (spread over the runs
#: by their RMS distance from the mean path, the median among them): more lines add nothing
#: a reader can see, and cost memory and time in proportion (1000 runs at 1500 points each
#: held 1.2 GB).
MAX_DRAWN_RUNS = 40


def runs_to_draw(rms: list[float | None], cap: int | None = None) -> list[int]:
    """Indices (ascending) of at most ``cap`` (default MAX_DRAWN_RUNS) runs to draw out of
    ``len(rms)``: evenly spaced in the order of ``rms`` (m: the report passes each run's
    RMS distance from the mean path, rms_path_deviation_m; None or not finite last), so
    the nearest and the farthest are drawn, and the median run (median_index) always."""
    cap = MAX_DRAWN_RUNS if cap is None else cap
    n = len(rms)
    if n <= cap:
        return list(range(n))
    def last_if_unknown(i: int) -> tuple[bool, float]:
        value = rms[i]
        return (True, 0.0) if value is None or not np.isfinite(value) else (False, value)

    order = sorted(range(n), key=last_if_unknown)
    picked = {order[round(k)] for k in np.linspace(0, n - 1, cap - 1)}
    median = median_index(rms)
    picked.add(order[(n - 1) // 2] if median is None else median)
    return sorted(picked)

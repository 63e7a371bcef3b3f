"""Many simulated patients practising side by side, each with its own plan, effort and
stiffness: the batch simulator of :mod:`rlfd_cli.sim.scenarios` with per-run tables.

The controller is the TNVIC itself (:class:`PerRunTNVIC` only swaps its per-tick 1/k lists
for (n, B) arrays, so row i holds every run's stiffness at tick i); robot and hand are the
same classes as everywhere else. Arrays: plans (n, B, 2) m, tremor (n, B, 2) N, noise (n, B)
N, k (n, B) N/m. Fewer runs than make arrays pay (:func:`rlfd_cli.tickmath.on_arrays`) go
one by one on floats, each through the TNVIC with its own table's k: the same bits.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.control.safety import SafetyLimits
from rlfd_cli.control.tnvic import TNVIC, ControlTable
from rlfd_cli.robot.loop import (
    AssistLog,
    TrialLog,
    record_transparent,
    run_assisted,
    run_assisted_batch,
)
from rlfd_cli.sim.people import ImpedanceHand
from rlfd_cli.sim.robot import RobotParameters, simulated_robot
from rlfd_cli.tickmath import ArrayOps, ScalarOps, on_arrays

FloatArray = NDArray[np.float64]


class PerRunTNVIC(TNVIC):
    """The TNVIC on B runs that share the mean path but not the stiffness: k_t, k_n (n, B)
    N/m, each column capped at the limits' k_max (the safety layer's cap, per run)."""

    def __init__(self, table: ControlTable, limits: SafetyLimits, k_t: FloatArray,
                 k_n: FloatArray) -> None:
        batch = k_t.shape[1]
        super().__init__(table, limits, ops=ArrayOps, batch=batch)
        if k_t.shape != (self.n, batch) or k_n.shape != (self.n, batch):
            raise ValueError(f"per-run stiffness must have shape ({self.n}, {batch})")
        if not (np.all(k_t > 0) and np.all(k_n > 0)):
            raise ValueError("stiffness must be positive")
        self._inv_kt: Any = 1.0 / np.minimum(k_t, limits.k_max)
        self._inv_kn: Any = 1.0 / np.minimum(k_n, limits.k_max)
        if table.phase is not None:  # each run reads its own phase: row j[b] of column b
            self._inv_kt = _PerRunColumn(self._inv_kt)
            self._inv_kn = _PerRunColumn(self._inv_kn)


class _PerRunColumn:
    """An (n, B) per-run table read at one index per run: ``[j]`` gives a[j[b], b] (B,)."""

    def __init__(self, a: FloatArray) -> None:
        self.a = a
        self.cols = np.arange(a.shape[1])

    def __getitem__(self, j: Any) -> FloatArray:
        return self.a[j, self.cols]


def _hand(plan_pos: FloatArray, plan_vel: FloatArray, shake: FloatArray,
          stiffness: FloatArray, damping: FloatArray, f_max: float) -> ImpedanceHand:
    return ImpedanceHand.following(plan_pos, plan_vel, shake, stiffness, damping, f_max,
                                   ArrayOps)


def _hand_alone(b: int, plan_pos: FloatArray, plan_vel: FloatArray, shake: FloatArray,
                stiffness: FloatArray, damping: FloatArray, f_max: float) -> ImpedanceHand:
    """Run b's hand on floats (the float tick): its columns as lists, its own K and B."""
    return ImpedanceHand.following(plan_pos[:, b], plan_vel[:, b], shake[:, b],
                                   float(stiffness[b]), float(damping[b]), f_max, ScalarOps)


def practise_assisted(table: ControlTable, limits: SafetyLimits, k_t: FloatArray,
                      k_n: FloatArray, plan_pos: FloatArray, plan_vel: FloatArray,
                      shake: FloatArray, noise: tuple[FloatArray, FloatArray],
                      arm_stiffness: FloatArray, arm_damping: FloatArray, f_max: float,
                      params: RobotParameters, side_by_side: bool | None = None
                      ) -> list[AssistLog]:
    """B assisted runs; arm_stiffness, arm_damping (B,) N/m, N*s/m; ``side_by_side`` as
    :func:`rlfd_cli.tickmath.on_arrays` takes it (the same logs either way)."""
    n, batch = plan_pos.shape[0], plan_pos.shape[1]
    state = ("j",) if table.phase is not None else ()
    if not on_arrays(batch, side_by_side):  # one by one on floats, each with its own k
        logs = []
        for b in range(batch):
            own = replace(table, k_t=np.minimum(k_t[:, b], limits.k_max),
                          k_n=np.minimum(k_n[:, b], limits.k_max))
            hand = _hand_alone(b, plan_pos, plan_vel, shake, arm_stiffness, arm_damping,
                               f_max)
            at = (float(table.mu[0, 0]), float(table.mu[0, 1]))
            robot = simulated_robot(params, hand, at, (noise[0][:, b], noise[1][:, b]))
            logs.append(run_assisted(robot, TNVIC(own, limits), n, state))
        return logs
    hand = _hand(plan_pos, plan_vel, shake, arm_stiffness, arm_damping, f_max)
    start = (np.full(batch, table.mu[0, 0]), np.full(batch, table.mu[0, 1]))
    robot = simulated_robot(params, hand, start, noise)
    return run_assisted_batch(robot, PerRunTNVIC(table, limits, k_t, k_n), n, batch, state)


def practise_alone(start: Any, plan_pos: FloatArray, plan_vel: FloatArray, shake: FloatArray,
                   noise: tuple[FloatArray, FloatArray], arm_stiffness: FloatArray,
                   arm_damping: FloatArray, f_max: float, params: RobotParameters,
                   side_by_side: bool | None = None) -> list[TrialLog]:
    """B trials of the patient alone (robot transparent); ``side_by_side`` as
    :func:`rlfd_cli.tickmath.on_arrays` takes it (the same logs either way)."""
    n, batch = plan_pos.shape[0], plan_pos.shape[1]
    if not on_arrays(batch, side_by_side):  # one by one on floats
        return [record_transparent(simulated_robot(
            params, _hand_alone(b, plan_pos, plan_vel, shake, arm_stiffness, arm_damping,
                                f_max),
            (float(start[0]), float(start[1])), (noise[0][:, b], noise[1][:, b])), n)
            for b in range(batch)]
    hand = _hand(plan_pos, plan_vel, shake, arm_stiffness, arm_damping, f_max)
    begin = (np.full(batch, float(start[0])), np.full(batch, float(start[1])))
    robot = simulated_robot(params, hand, begin, noise)
    log = record_transparent(robot, n)
    return [TrialLog(log.t, log.position[:, b], log.force[:, b]) for b in range(batch)]


def tunnel_force(position: FloatArray, table: ControlTable, k_t: FloatArray,
                 k_n: FloatArray, index: NDArray[np.intp] | None = None) -> FloatArray:
    """The assistance the tunnel exerts, F = -R^T diag(k_t, k_n) R (x - mu) (r, 2) N, for a
    run's positions (r, 2) m with its own k_t, k_n (n,) N/m (held after the schedule's end),
    read at the clock's tick or at ``index`` (r,), the table index each tick read (the
    progress reference's logged phase)."""
    r = position.shape[0]
    idx = np.minimum(np.arange(r) if index is None else index, table.t.shape[0] - 1)
    c, s = np.cos(table.theta[idx]), np.sin(table.theta[idx])
    d = position - table.mu[idx]
    e_t = c * d[:, 0] + s * d[:, 1]
    e_n = -s * d[:, 0] + c * d[:, 1]
    f_t, f_n = -k_t[idx] * e_t, -k_n[idx] * e_n
    return np.column_stack([c * f_t - s * f_n, s * f_t + c * f_n])

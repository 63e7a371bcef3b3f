"""The Tangential-Normal Varying Impedance Controller, one 1 kHz tick at a time (Algorithm I).

Sign convention (ours): ``f`` is the force the patient applies to the handle, in the world
frame, positive in the direction of the push. The impedance models (eqs 4-5) are written as
c xi' + k xi = +F_TN, so the handle yields in the direction the patient pushes and a constant
push F along an axis settles at xi = F / k. (The paper's -F is its sensor's sign.)

Integration: because c = tau k on both axes (eq. 11), eqs 4-5 are xi' = (K^-1 F_TN - xi) / tau
with one time constant for both axes. We integrate the deviation ``e`` in the world frame,
e' = (R^T K^-1 R F - e) / tau, so the state does not jump when the frame rotates, and
discretise it exactly for a force held over the tick (zero-order hold):
e <- g + (e - g) exp(-T / tau), with g = R^T K^-1 R F. The command is mu + e (eq. 12).

Reference: the table is read at the clock's tick (the paper) or, with a table built for the
progress reference (``ControlTable.phase``), at the phase the measured handle has reached
along the mean path (:mod:`rlfd_cli.control.phase`); the tick then also advances the phase.

The tick is arithmetic only: the same code runs on Python floats (one run, the real-time path)
or on numpy arrays (many runs side by side); ``ops`` supplies sqrt/maximum for either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.control.phase import PhaseLaw, band_ticks, path_speed, rate_bounds
from rlfd_cli.control.safety import (
    STOP_FORCE_MISSING,
    STOP_FORCE_TRIP,
    STOP_OUTSIDE_WORKSPACE,
    SafetyLimits,
    limit_stiffness_rise,
    spans,
)
from rlfd_cli.model.schedule import Schedule
from rlfd_cli.tickmath import ScalarOps


@dataclass(frozen=True)
class ControlTable:
    """Per-tick values the controller reads, with the safety layer's changes applied.

    k_t, k_n (n,) N/m as applied (capped, rise-limited); events: what the layer changed;
    phase: None to read the table at the clock, else the progress reference's law.
    """

    t: NDArray[np.float64]
    mu: NDArray[np.float64]
    theta: NDArray[np.float64]
    k_t: NDArray[np.float64]
    k_n: NDArray[np.float64]
    tau: float
    dt: float
    events: list[dict[str, Any]]
    phase: PhaseLaw | None = None

    @property
    def run_ticks_extra(self) -> int:
        """Ticks a run may need beyond the schedule's for its phase to reach the end (the
        progress reference's lag band; 0 on the clock)."""
        return band_ticks(self.phase, int(self.t.shape[0]))


def control_table(schedule: Schedule, limits: SafetyLimits,
                  phase: PhaseLaw | None = None) -> ControlTable:
    """Apply the k_max cap and the optional stiffness-rise limit to a stored schedule.

    With the progress reference (``phase``) the schedule is read at up to r_max phase seconds
    per second, so the rise limit r (N/m/s, real time) is applied over the phase as
    r / r_max: the stiffness then rises no faster than r at any admissible pace, and is
    still never below the learnt stiffness at the place it belongs to."""
    events: list[dict[str, Any]] = []
    fastest = rate_bounds(phase)[1]
    k_axes = {}
    for axis in ("t", "n"):
        k = np.asarray(getattr(schedule, f"k_{axis}"), dtype=float)
        over = k > limits.k_max
        if over.any():
            events.append({"kind": "stiffness_capped", "axis": axis, "ticks": int(over.sum()),
                           "max_learnt_n_per_m": float(k.max()), "k_max_n_per_m": limits.k_max,
                           "spans_s": spans(over, schedule.t)})
            k = np.minimum(k, limits.k_max)
        if limits.stiffness_rise_limit:
            raised = limit_stiffness_rise(schedule.t, k, limits.stiffness_rise_limit / fastest)
            changed = raised > k * (1 + 1e-12)
            if changed.any():
                event = {"kind": "stiffness_rise_limited", "axis": axis,
                         "ticks": int(changed.sum()),
                         "limit_n_per_m_s": limits.stiffness_rise_limit,
                         "spans_s": spans(changed, schedule.t)}
                if phase is not None:
                    event["phase_rate_max"] = fastest
                events.append(event)
            k = raised
        k_axes[axis] = k
    return ControlTable(schedule.t, schedule.mu, schedule.theta, k_axes["t"], k_axes["n"],
                        schedule.tau, schedule.dt, events, phase)


class TNVIC:
    """Algorithm I. ``step(x1, x2, f1, f2)`` once per tick (measured handle position, m, and
    interaction force, N, world frame) returns the desired position and whether the run may
    go on; works on floats (one run) or (B,) arrays with ``ops=ArrayOps``.

    ``j`` is the table index the last tick read (the clock's tick, or the phase's); ``phase``
    the phase in s (the clock's time on the clock reference).
    """

    def __init__(self, table: ControlTable, limits: SafetyLimits, *, ops: Any = ScalarOps,
                 batch: int | None = None) -> None:
        self.table = table
        self.ops = ops
        self.n = int(table.t.shape[0])
        self.law = table.phase
        # Plain lists: indexing them in the tick is faster than numpy scalar access. With
        # the progress reference and a batch each run reads its own index: numpy gathers.
        gather = self.law is not None and batch is not None

        def col(a: NDArray[np.float64]) -> Any:
            return np.ascontiguousarray(a, dtype=float) if gather else a.tolist()

        self._mu1 = col(table.mu[:, 0])
        self._mu2 = col(table.mu[:, 1])
        self._cos = col(np.cos(table.theta))
        self._sin = col(np.sin(table.theta))
        self._inv_kt = col(1.0 / table.k_t)
        self._inv_kn = col(1.0 / table.k_n)
        const = ops.const  # the tick's constants as its path's cheapest operands
        self._alpha = const(math.exp(-table.dt / table.tau))
        self._step_max = const(limits.max_speed * table.dt)
        self._trip2 = const(limits.force_trip ** 2)
        (lo1, hi1), (lo2, hi2) = limits.workspace
        self._lo1, self._hi1, self._lo2, self._hi2 = (const(v) for v in (lo1, hi1, lo2, hi2))
        zero = 0.0 if batch is None else np.zeros(batch)
        self.i = 0
        self.j: Any = 0 if batch is None else np.zeros(batch, dtype=np.intp)
        self.e1 = zero
        self.e2 = zero
        self.cmd1 = self._mu1[0] + zero
        self.cmd2 = self._mu2[0] + zero
        if self.law is not None:
            law = self.law
            self._s = zero + 0.0  # phase, in ticks
            # 1 / (tau_phase max(|mu'|, v_floor)), 1/m: the phase rate's change per m of lead
            self._inv_v = col(1.0 / (law.tau_phase * np.maximum(
                path_speed(table.mu, table.dt), law.v_floor)))
            self._r_min, self._r_max = const(law.r_min), const(law.r_max)
            self._one, self._half = const(1.0), const(0.5)
            self._band = band_ticks(law, self.n)
            self._next: Any = self.j + 0
        # Runs at their own phases: the tick's seven table values in one gather, (7, n) read
        # at j -> (7, B) (eleven separate gathers cost ~10 us a tick on 500 runs). Stacked
        # at the first tick, from the columns then in place: a subclass that gives each run
        # its own stiffness (sim.practice.PerRunTNVIC) keeps reading its own 1/k.
        self._rows: Any = None
        self._gather = gather
        self._stacked: Any = None
        self._own_k = (self._inv_kt, self._inv_kn)

    def _stack(self) -> NDArray[np.float64]:
        """The columns one gather reads per tick: mu, cos, sin, 1 / (tau_phase |mu'|), and
        1/k_t, 1/k_n while they are still the table's."""
        columns = [self._mu1, self._mu2, self._cos, self._sin, self._inv_v]
        if self._inv_kt is self._own_k[0] and self._inv_kn is self._own_k[1]:
            columns += [self._inv_kt, self._inv_kn]
        return np.stack(columns)

    @property
    def phase(self) -> Any:
        """The phase (s) the last tick read the table at (the clock's time on the clock)."""
        return self.j * self.table.dt

    def start_at(self, x1: Any, x2: Any) -> None:
        """Begin where the handle is (x, m, measured), before the first step: the deviation
        state starts at the handle's offset from the mean path, which eqs 4-5 then relax
        with tau, and the speed limit is measured from the handle. The state is set one tick
        before t = 0, e = (x - mu(0)) / exp(-T/tau), so that with no push the first command
        is exactly x (a push adds its own (1 - exp(-T/tau)) g, as on every tick). A handle
        at mu(0) leaves the controller exactly as constructed."""
        alpha = self._alpha
        self.e1 = (x1 - self._mu1[0]) / alpha
        self.e2 = (x2 - self._mu2[0]) / alpha
        self.cmd1 = x1 + 0.0
        self.cmd2 = x2 + 0.0

    def _index(self, x1: Any, x2: Any) -> Any:
        """This tick's table index; advances the clock and the phase (see
        :mod:`rlfd_cli.control.phase`): tick i reads the phase s_i (s_0 = 0), and the hand's
        lead measured there sets s_{i+1}. A hand exactly on schedule reads the clock's ticks."""
        i = self.i
        self.i = i + 1
        if self.law is None:
            self.j = j = i if i < self.n else self.n - 1
            return j
        self.j = j = self._next
        ops = self.ops
        if self._gather:
            if self._stacked is None:
                self._stacked = self._stack()
            self._rows = rows = tuple(self._stacked.take(j, axis=1))
            lead = ((x1 - rows[0]) * rows[2] + (x2 - rows[1]) * rows[3]) * rows[4]
        else:
            lead = ((x1 - self._mu1[j]) * self._cos[j] + (x2 - self._mu2[j]) * self._sin[j]) \
                * self._inv_v[j]
        s = self._s + ops.clip(self._one + lead, self._r_min, self._r_max)
        top = self.n - 1
        self._s = s = ops.clip(s, ops.const(min(i + 1 - self._band, top)),
                               ops.const(min(i + 1 + self._band, top)))
        if isinstance(s, np.ndarray):
            self._next = (s + self._half).astype(np.intp)
        else:
            self._next = int(s + 0.5)
        return j

    def step(self, x1: Any, x2: Any, f1: Any, f2: Any) -> tuple[Any, Any, Any, Any]:
        """One tick with the measured handle position (m) and force (N), world frame.

        Returns (x1_des, x2_des, force_ok, command_ok): force_ok is False for a force above
        the trip level or NaN (missing); command_ok is False for a command outside the
        workspace. After the schedule's last tick the final target is held. The clock
        reference ignores x1, x2.
        """
        i = self._index(x1, x2)
        rows = self._rows
        if rows is None:
            mu1, mu2, c, s = self._mu1[i], self._mu2[i], self._cos[i], self._sin[i]
            inv_kt, inv_kn = self._inv_kt[i], self._inv_kn[i]
        elif len(rows) == 7:  # gathered by _index
            mu1, mu2, c, s, _, inv_kt, inv_kn = rows
        else:  # the path gathered, each run's own stiffness read apart
            mu1, mu2, c, s, _ = rows
            inv_kt, inv_kn = self._inv_kt[i], self._inv_kn[i]
        # Patient force into T-N (eq. 7), steady deviation K^-1 F_TN, back to the world frame.
        xt = (c * f1 + s * f2) * inv_kt
        xn = (c * f2 - s * f1) * inv_kn
        g1 = c * xt - s * xn
        g2 = s * xt + c * xn
        alpha = self._alpha
        self.e1 = e1 = g1 + (self.e1 - g1) * alpha  # eqs 4-5, exact for a held force
        self.e2 = e2 = g2 + (self.e2 - g2) * alpha
        d1 = mu1 + e1 - self.cmd1  # eq. 12, as a step from the last command
        d2 = mu2 + e2 - self.cmd2
        ops = self.ops
        length = ops.sqrt(d1 * d1 + d2 * d2)
        scale = self._step_max / ops.maximum(length, self._step_max)  # commanded-speed limit
        self.cmd1 = x1 = self.cmd1 + d1 * scale
        self.cmd2 = x2 = self.cmd2 + d2 * scale
        force_ok = f1 * f1 + f2 * f2 <= self._trip2  # False for NaN too
        command_ok = (self._lo1 <= x1) & (x1 <= self._hi1) & (self._lo2 <= x2) & (x2 <= self._hi2)
        return x1, x2, force_ok, command_ok


def stop_reason(f1: float, f2: float, force_ok: bool) -> str:
    """Which protective stop a failed check means: missing (NaN) force, trip, or workspace."""
    if not force_ok:
        return STOP_FORCE_MISSING if (f1 != f1 or f2 != f2) else STOP_FORCE_TRIP
    return STOP_OUTSIDE_WORKSPACE

"""Safety settings that ``rlfd check --tune`` searches and ``rlfd assist`` applies.

Two changes to the learnt schedule, smallest first:

* the stiffness-rise limit r (N/m/s, :func:`rlfd_cli.control.safety.limit_stiffness_rise`):
  the stiffness starts rising early, before a gap, never below the learnt one;
* a stiffness floor where the clearance is short: with c(t) the clearance of the mean path
  mu(t) to the nearest wall (distance to the wall's centre line less the reach, m), the static
  deviation under a full push f_max / k must stay below c(t) / gamma, so
  k(t) >= gamma f_max / c(t) (capped at k_max; ``floor_factor`` gamma >= 1). Where the mean
  path is far from every wall the floor is below the learnt stiffness and changes nothing.

Both only ever raise the stiffness (less freedom, never less assistance) and keep c = tau k.

The **wall floor** is that floor at gamma = :data:`WALL_FLOOR` = 1, applied to every run
whatever the tuning (:func:`apply_tuning`; a tuning's floor_factor only raises gamma): the
stiffness the paper's rule gives, k = f_max / 3 sigma, lets a full push move the handle
3 sigma from the target, and where the demonstrations spread near a wall that reaches it.
Since the rendered impedance is first order (:func:`capacity_margins`), k >= f_max / c keeps
a push of up to f_max off every wall from the mean path at constant k; where the clearance
shrinks, the deviation lags the stiffness by tau, so the floor also rises ahead of the
narrowing, by as little as keeps the lagged deviation within c (:func:`lag_floor`, at every
rate the reference reads the schedule at). All within k_max, which it cannot pass (a
capacity problem, said by ``rlfd fit``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.control.phase import PhaseLaw, rate_bounds
from rlfd_cli.geometry import to_gap_frame, wall_distance
from rlfd_cli.model.schedule import Schedule


@dataclass(frozen=True)
class Tuning:
    """stiffness_rise_limit N/m/s (None: off); floor_factor gamma (None: no floor)."""

    stiffness_rise_limit: float | None = None
    floor_factor: float | None = None

    def __post_init__(self) -> None:
        for name in ("stiffness_rise_limit", "floor_factor"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")

    @property
    def is_default(self) -> bool:
        return self.stiffness_rise_limit is None and self.floor_factor is None

    def as_attrs(self) -> dict[str, Any]:
        return {"stiffness_rise_limit_n_per_m_s": self.stiffness_rise_limit,
                "floor_factor": self.floor_factor}

    @classmethod
    def from_attrs(cls, attrs: dict[str, Any] | None) -> Tuning:
        attrs = attrs or {}
        return cls(attrs.get("stiffness_rise_limit_n_per_m_s"), attrs.get("floor_factor"))

    def describe(self) -> str:
        parts = []
        if self.stiffness_rise_limit:
            parts.append(f"stiffness-rise limit {self.stiffness_rise_limit:g} N/m/s")
        if self.floor_factor:
            parts.append(f"stiffness floor {self.floor_factor:g} f_max / clearance")
        return ", ".join(parts) or "none (the learnt schedule)"


#: The floor factor every run gets (module docstring): a full push stays off the walls.
WALL_FLOOR = 1.0

#: The search order of ``rlfd check --tune``: smallest change first (every rung has the wall
#: floor, gamma = 1, so the floors tried are above it).
TUNE_LADDER = (
    Tuning(2000.0), Tuning(1000.0), Tuning(500.0), Tuning(250.0),
    Tuning(500.0, 1.25), Tuning(500.0, 1.5), Tuning(500.0, 2.0),
)


def path_clearance(schedule: Schedule, task: Any) -> NDArray[np.float64]:
    """Clearance (m) of the mean path mu(t) (n,) to the nearest wall, less the reach."""
    distance = np.min([wall_distance(schedule.mu, gap) for gap in task.gaps], axis=0)
    return distance - task.reach


def crossing_offsets(schedule: Schedule, task: Any) -> dict[str, float]:
    """Per gap name: how far (m, >= 0) along the wall from the opening's centre the mean path
    mu(t) crosses the wall, at the crossing of the wall's line nearest the centre within
    the wall's length (linear interpolation between ticks; crossings of the line beyond the
    wall's ends pass it by); 0 where it never crosses the wall (the check's passages and
    goal judge such a path)."""
    out = {}
    for gap in task.gaps:
        frame = to_gap_frame(schedule.mu, gap)
        s, n = frame[:, 0], frame[:, 1]
        i = np.flatnonzero(np.signbit(n[1:]) != np.signbit(n[:-1]))
        step = n[i] - n[i + 1]
        frac = np.divide(n[i], step, out=np.zeros(i.shape), where=step != 0)
        along = np.abs(s[i] + frac * (s[i + 1] - s[i]))
        along = along[along <= gap.wall_length / 2]
        out[gap.name] = float(along.min()) if along.size else 0.0
    return out


def capacity_margins(task: Any, f_max: float, k_max: float,
                     schedule: Schedule | None = None) -> dict[str, float]:
    """Per gap name (m): half its opening, less the reach (handle radius + half the wall),
    less the deflection f_max / k_max of the stiffest spring allowed, and with ``schedule``
    less the learnt mean path's offset from the opening's centre where it crosses the wall
    (:func:`crossing_offsets`): the room left on the nearer side of the opening.

    Below zero no schedule within k_max holds a full f_max push off that wall (without a
    schedule: even from the centre of the opening; with one: from where the learnt path
    passes). Neither the learnt stiffness nor any tuning (whose floor is capped at k_max too)
    can pass a check whose pushes reach f_max there.

    No dynamic term at k_max: the rendered impedance is first order (eqs 4-5 with c = tau k,
    eq. 11), so at constant k the deviation is
    xi(t) = int_0^inf exp(-u / tau) / tau F(t - u) du / k, a positive kernel of unit
    integral: |xi| <= max |F| / k for every push waveform, and a step reaches F / k without
    overshoot. (A mass-spring-damper would overshoot below damping ratio 1, but the position
    loop hides the robot's mass; the peak is measured on the simulated robot in
    tests/test_capacity_dynamics.py.) Where k changes, the deviation lags it:
    :func:`lag_floor`."""
    offsets = crossing_offsets(schedule, task) if schedule is not None else {}
    return {gap.name: gap.width / 2 - task.reach - f_max / k_max - offsets.get(gap.name, 0.0)
            for gap in task.gaps}


def capacity_problems(task: Any, f_max: float, k_max: float,
                      schedule: Schedule | None = None) -> list[str]:
    """One sentence per gap whose :func:`capacity_margins` is below zero (empty: none)."""
    offsets = crossing_offsets(schedule, task) if schedule is not None else {}
    out = []
    for name, margin in capacity_margins(task, f_max, k_max, schedule).items():
        if margin >= 0:
            continue
        offset = offsets.get(name, 0.0)
        where = (f", and the learnt mean path crosses {1e3 * offset:.2f} mm off the opening's "
                 "centre" if offset > 0 else "")
        cure = ("a mean path nearer the centre (demonstrations through the middle of the "
                "opening, or more of them and a new fit), a higher k_max or a lower "
                "f_max (the patient's profile), a smaller handle or a wider gap"
                if offset > 0 and margin + offset >= 0 else
                "a higher k_max or a lower f_max (the patient's profile), a smaller handle or "
                "a wider gap")
        out.append(f"gap {name}: a full {f_max:g} N push deflects the handle "
                   f"{1e3 * f_max / k_max:.2f} mm even at k_max = {k_max:g} N/m{where}, "
                   f"{-1e3 * margin:.2f} mm more than its clear half-opening, so no stiffness "
                   f"schedule can keep it off that wall; only {cure} can")
    return out


def lag_floor(k: NDArray[np.float64], room: NDArray[np.float64], f_max: float,
              k_max: float, lag: float, dt: float) -> NDArray[np.float64]:
    """The smallest stiffness k' >= k (n,) N/m, capped at ``k_max``, whose lagged
    compliance keeps a push of up to ``f_max`` within ``room`` (n,) m at every tick.

    With damping c = tau k (eq. 11, K and C in the world frame alike) the deviation from the
    target obeys xi' = (K^-1 F - xi) / tau: it follows F / k through a first-order lag, so
    |xi(t)| <= f_max y(t) with y the compliance 1 / k filtered by exp(-u / lag) / lag. A
    floor k >= f_max / room holds a push off the wall only at constant k: where the room
    shrinks faster than the lag, the deviation built up under the softer stiffness just
    before is still there. Discretely (exact for stiffness held over each tick),
    y_i = a y_(i-1) + (1 - a) / k'_i, a = exp(-dt / lag), and the bound is y_i <= room_i /
    f_max. Backward, Y_i = min(room_i / f_max, (Y_(i+1) - (1 - a) / k_max) / a) is the most
    compliance at i from which every later tick can still be met at k_max; forward, each
    tick takes the least stiffness that keeps y_i <= Y_i (k_max where none can: a capacity
    problem, said by ``rlfd fit``). The filter starts settled (y_0 = 1 / k'_0). ``lag``:
    tau times the fastest rate at which the schedule is read (phase s per s), since the
    deviation lags in real time."""
    k = np.minimum(np.asarray(k, dtype=float), k_max)
    n = k.shape[0]
    if n == 0:
        return k
    a = math.exp(-dt / lag)
    soft = 1.0 / k_max
    allowed = (np.maximum(room, 0.0) / f_max).tolist()
    for i in range(n - 2, -1, -1):  # the bound a later tick puts on this one
        later = (allowed[i + 1] - (1.0 - a) * soft) / a
        if later < allowed[i]:
            allowed[i] = later
    learnt = (1.0 / k).tolist()
    compliance = list(learnt)
    y = None
    for i in range(n):
        c = learnt[i]
        if y is None:
            c = max(min(c, allowed[i]), soft)
        else:
            c = max(min(c, (allowed[i] - a * y) / (1.0 - a)), soft)
        compliance[i] = c
        y = c if y is None else a * y + (1.0 - a) * c
    lowered = np.asarray(compliance) < np.asarray(learnt)  # elsewhere k itself, to the bit
    return np.where(lowered, np.maximum(k, 1.0 / np.asarray(compliance)), k)


def apply_floor(schedule: Schedule, task: Any, floor_factor: float,
                rates: tuple[float, ...] = (1.0,)) -> Schedule:
    """The schedule with k >= gamma f_max / c(t) on both axes, raised further ahead of a
    narrowing so that the deviation's lag cannot carry a push into the wall
    (:func:`lag_floor` over the room c(t) / gamma, for the schedule read at each of
    ``rates``, phase s per s: the lag in schedule time is tau times the rate), capped at
    k_max; c = tau k.

    Which rate is worst depends on the schedule: a slow read (short lag in schedule time)
    forgets a stiffer stretch just passed sooner, a fast one (long lag) carries a softer
    one further into a narrowing. The progress reference reads it at any rate in [r_min,
    r_max]; the floor holds for each constant rate of ``rates`` (its bounds and 1)."""
    clearance = np.maximum(path_clearance(schedule, task), 1e-6)
    floor = np.minimum(floor_factor * schedule.f_max / clearance, schedule.k_max)
    room = clearance / floor_factor

    def floored(k: NDArray[np.float64]) -> NDArray[np.float64]:
        k = np.maximum(k, floor)
        return np.max([lag_floor(k, room, schedule.f_max, schedule.k_max,
                                 schedule.tau * rate, schedule.dt) for rate in rates], axis=0)

    k_t, k_n = floored(schedule.k_t), floored(schedule.k_n)
    return dataclasses.replace(schedule, k_t=k_t, k_n=k_n, c_t=schedule.tau * k_t,
                               c_n=schedule.tau * k_n)


def floor_of(tuning: Tuning | None) -> float:
    """The floor factor gamma a run under ``tuning`` gets: the wall floor, or the tuning's if
    that is higher."""
    extra = None if tuning is None else tuning.floor_factor
    return WALL_FLOOR if extra is None else max(WALL_FLOOR, extra)


def apply_tuning(schedule: Schedule, task: Any, tuning: Tuning | None,
                 law: PhaseLaw | None = None) -> Schedule:
    """The schedule the controller should use under ``tuning``, read by the reference of
    ``law`` (None: the clock): the floor of :func:`floor_of` (the wall floor at least,
    module docstring) on both axes, its lag at the law's rate bounds and 1; the rise limit is
    applied by the safety layer, :func:`rlfd_cli.control.tnvic.control_table`."""
    slow, fast = rate_bounds(law)
    return apply_floor(schedule, task, floor_of(tuning), tuple(sorted({slow, 1.0, fast})))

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
a push of up to f_max off every wall from the mean path; within k_max, which it cannot pass
(a capacity problem, said by ``rlfd fit``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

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
    mu(t) crosses the gap's wall line, at its first crossing (linear interpolation between
    ticks); 0 where it never crosses (the check's passages and goal judge such a path)."""
    out = {}
    for gap in task.gaps:
        frame = to_gap_frame(schedule.mu, gap)
        s, n = frame[:, 0], frame[:, 1]
        change = np.flatnonzero(np.signbit(n[1:]) != np.signbit(n[:-1]))
        along = 0.0
        if change.size:
            i = int(change[0])
            frac = n[i] / (n[i] - n[i + 1]) if n[i] != n[i + 1] else 0.0
            along = s[i] + frac * (s[i + 1] - s[i])
        out[gap.name] = float(abs(along))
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

    No dynamic term: the rendered impedance is first order (eqs 4-5 with c = tau k, eq. 11),
    so at constant k the deviation is xi(t) = int_0^inf exp(-u / tau) / tau F(t - u) du / k,
    a positive kernel of unit integral: |xi| <= max |F| / k for every push waveform, and a
    step reaches F / k without overshoot. (A mass-spring-damper would overshoot below
    damping ratio 1, but the position loop hides the robot's mass; the peak is measured on
    the simulated robot in tests/test_capacity_dynamics.py.)"""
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


def apply_floor(schedule: Schedule, task: Any, floor_factor: float) -> Schedule:
    """The schedule with k >= gamma f_max / c(t) on both axes, capped at k_max, c = tau k."""
    clearance = np.maximum(path_clearance(schedule, task), 1e-6)
    floor = np.minimum(floor_factor * schedule.f_max / clearance, schedule.k_max)
    k_t = np.maximum(schedule.k_t, floor)
    k_n = np.maximum(schedule.k_n, floor)
    return dataclasses.replace(schedule, k_t=k_t, k_n=k_n, c_t=schedule.tau * k_t,
                               c_n=schedule.tau * k_n)


def floor_of(tuning: Tuning | None) -> float:
    """The floor factor gamma a run under ``tuning`` gets: the wall floor, or the tuning's if
    that is higher."""
    extra = None if tuning is None else tuning.floor_factor
    return WALL_FLOOR if extra is None else max(WALL_FLOOR, extra)


def apply_tuning(schedule: Schedule, task: Any, tuning: Tuning | None) -> Schedule:
    """The schedule the controller should use under ``tuning``: the floor of
    :func:`floor_of` (the wall floor at least, module docstring) on both axes; the rise limit
    is applied by the safety layer, :func:`rlfd_cli.control.tnvic.control_table`."""
    return apply_floor(schedule, task, floor_of(tuning))

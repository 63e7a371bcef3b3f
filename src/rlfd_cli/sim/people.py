"""Simulated people holding the handle, each seeded and documented.

* :func:`demonstration_plan`: the therapist and the patient cooperating (Fig. 7b). Their joint
  plan passes through via points placed on the task: before, in and after every gap, and in
  the wide stretches between. Trial to trial the via points vary across the path by an amount
  that is small in the gaps (a fraction of the opening) and large where the way is wide, and
  the hand moves slower through the gaps, as the paper describes (section IV.B-C).
* :func:`patient_intention`: the patient alone (Fig. 7a): a minimum-jerk movement from A
  toward the decoy B' (not B), with a small aiming error.
* :class:`ImpedanceHand`: a hand pulling the handle toward a planned path through an arm
  impedance, plus tremor, with its force optionally limited (the patient's f_max).
* :class:`ConstantForce`: a prescribed force (the worst-case test of Fig. 10).

Plans are arrays over the 1 kHz grid: (n,) for one run, or (n, B) for B runs side by side.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.geometry import passage_normal
from rlfd_cli.tickmath import ScalarOps


@dataclass(frozen=True)
class DemonstrationStyle:
    """How the simulated therapist demonstrates. Lengths m, times s, forces N."""

    approach_distance: float = 0.04  # via points this far before/after each gap centre: the
    # therapist lines the handle up with a gap and crosses it straight
    wide_spread: float = 0.010  # std across the path of via points where the way is wide
    gap_margin: float = 0.008  # the therapist keeps the handle this far from a gap's edges
    edge_spread: float = 1.3  # spread at the approach/exit points relative to the centre
    start_spread: float = 0.0005  # std of the start (the handle starts at A)
    goal_spread: float = 0.0015  # std of the end point around B
    gap_speed_factor: float = 0.5  # speed through a gap relative to the wide stretches
    duration_jitter: float = 0.02  # relative std of a trial's total duration
    knot_time_jitter: float = 0.04  # relative std of each segment's duration
    guide_stiffness: float = 1000.0  # N/m: the two people's combined hold on the plan
    guide_damping: float = 60.0  # N*s/m
    tremor_amplitude: float = 0.5  # N: the patient's tremor, damped by the therapist
    goal_hold: float = 1.0  # s: they rest at B before the recording stops

    def as_attrs(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class PatientStyle:
    """The patient alone (CP-like, section IV.A): weak arm impedance, tremor, wrong target."""

    arm_stiffness: float = 300.0  # N/m: pull toward the intended path
    arm_damping: float = 15.0  # N*s/m
    tremor_hz: tuple[float, float] = (4.0, 6.0)  # tremor frequency drawn in this range
    tremor_amplitude: float = 2.0  # N per axis
    duration_jitter: float = 0.05  # relative std of the intended movement time
    aim_error: float = 0.005  # m: std of the intended end point around B'
    pace: float = 1.0  # F: the patient intends to move F times the demonstrated pace, so the
    # intended movement time is the task's movement time / F (rlfd assist --patient-pace)

    def __post_init__(self) -> None:
        if not (isinstance(self.pace, int | float) and math.isfinite(self.pace)
                and self.pace > 0):
            raise ValueError(f"pace must be a positive number, got {self.pace!r}")

    def as_attrs(self) -> dict[str, Any]:
        return asdict(self)


def _direction(v: NDArray[np.float64]) -> NDArray[np.float64]:
    norm = np.linalg.norm(v)
    return v / norm if norm > 0 else np.array([1.0, 0.0])


def gap_spread(width: float, style: DemonstrationStyle) -> float:
    """Std (m) across the path at a gap's centre: 3 sigma fills the half-opening less the
    therapist's safety margin, (width / 2 - margin) / 3, and at least 0.5 mm. A narrower gap
    gets disproportionately less variation (40 mm -> 4 mm, 25 mm -> 1.5 mm)."""
    return max((0.5 * width - style.gap_margin) / 3.0, 0.0005)


def via_points(task: Any, style: DemonstrationStyle):
    """Nominal via points (P, 2) m, their spreads across the path (P,) m, the direction the
    path must have there ((P, 2), zero where free), and which segments are slow (P - 1,).

    Per gap: a point in the wide stretch before it, then approach, centre and exit points on
    the line through the opening, crossed straight along the passage direction. After the
    last gap the way to B stays tight (the paper's therapist varied little from D to B).
    """
    start = np.asarray(task.start, dtype=float)
    goal = np.asarray(task.goal.position, dtype=float)
    points, spreads, heading, slow = [start], [style.start_spread], [np.zeros(2)], []
    previous = start
    gaps = list(task.gaps)
    for j, gap in enumerate(gaps):
        centre = np.asarray(gap.centre, dtype=float)
        following = np.asarray(gaps[j + 1].centre, dtype=float) if j + 1 < len(gaps) else goal
        normal = passage_normal(gap)
        if np.dot(following - previous, normal) < 0:
            normal = -normal
        approach = centre - style.approach_distance * normal
        spread = gap_spread(gap.width, style)
        points += [0.5 * (previous + approach), approach, centre,
                   centre + style.approach_distance * normal]
        spreads += [style.wide_spread, style.edge_spread * spread, spread,
                    style.edge_spread * spread]
        heading += [np.zeros(2), normal, normal, normal]
        slow += [False, False, True, True]  # approach -> centre -> exit is slow
        previous = points[-1]
    last_edge = spreads[-1]
    points += [0.5 * (previous + goal), goal]
    spreads += [last_edge, style.goal_spread]
    heading += [np.zeros(2), np.zeros(2)]
    slow += [False, False]
    return np.array(points), np.array(spreads), np.array(heading), np.array(slow)


def hermite_path(knot_t: NDArray, knot_p: NDArray, t: NDArray,
                 heading: NDArray | None = None):
    """Cubic Hermite curve through knots (P,) s, (P, 2) m with Catmull-Rom tangents and zero
    velocity at both ends; where ``heading`` (P, 2) is a unit vector the tangent keeps its
    speed but takes that direction. Returns position and velocity (n, 2) at times t."""
    m = np.zeros_like(knot_p)
    m[1:-1] = (knot_p[2:] - knot_p[:-2]) / (knot_t[2:] - knot_t[:-2])[:, None]
    if heading is not None:
        fixed = np.linalg.norm(heading, axis=1) > 0
        m[fixed] = heading[fixed] * np.linalg.norm(m[fixed], axis=1)[:, None]
    j = np.clip(np.searchsorted(knot_t, t, side="right") - 1, 0, len(knot_t) - 2)
    h = (knot_t[j + 1] - knot_t[j])[:, None]
    s = ((t - knot_t[j])[:, None] / h).clip(0.0, 1.0)
    p0, p1, m0, m1 = knot_p[j], knot_p[j + 1], m[j] * h, m[j + 1] * h
    s2, s3 = s * s, s * s * s
    pos = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 \
        + (s3 - s2) * m1
    vel = ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * p1
           + (3 * s2 - 2 * s) * m1) / h
    return pos, vel


def demonstration_plan(task: Any, style: DemonstrationStyle, rng: np.random.Generator,
                       dt: float = 1e-3):
    """One cooperative demonstration's plan: t (n,) s, position (n, 2) m, velocity (n, 2);
    the last ``style.goal_hold`` s rest at the end point."""
    nominal, spreads, heading, slow = via_points(task, style)
    points = nominal.copy()
    for k in range(len(points)):  # vary each via point across the local path direction
        before = nominal[max(k - 1, 0)]
        after = nominal[min(k + 1, len(nominal) - 1)]
        tangent = _direction(after - before)
        points[k] += rng.normal(0.0, spreads[k]) * np.array([-tangent[1], tangent[0]])
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    weights = lengths / np.where(slow, style.gap_speed_factor, 1.0)
    weights *= np.exp(rng.normal(0.0, style.knot_time_jitter, weights.shape))
    duration = task.movement_time * (1.0 + style.duration_jitter * rng.normal())
    knot_t = np.concatenate([[0.0], np.cumsum(weights / weights.sum() * duration)])
    t = np.arange(round((duration + style.goal_hold) / dt) + 1) * dt
    pos, vel = hermite_path(knot_t, points, t, heading)
    return t, pos, vel


def minimum_jerk(p0: NDArray, p1: NDArray, duration: float, t: NDArray):
    """Minimum-jerk movement p0 -> p1 (m) in ``duration`` s: position and velocity (n, 2);
    holds p1 afterwards."""
    s = np.clip(t / duration, 0.0, 1.0)[:, None]
    shape = 10 * s**3 - 15 * s**4 + 6 * s**5
    rate = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    return p0 + (p1 - p0) * shape, (p1 - p0) * rate


def patient_intention(task: Any, style: PatientStyle, rng: np.random.Generator, t: NDArray):
    """The patient's own plan: minimum jerk from A to (about) the decoy B', in the task's
    movement time / ``style.pace`` (same draws at every pace)."""
    aim = np.asarray(task.decoy, dtype=float) + rng.normal(0.0, style.aim_error, 2)
    duration = task.movement_time * (1.0 + style.duration_jitter * rng.normal()) / style.pace
    return minimum_jerk(np.asarray(task.start, dtype=float), aim, max(duration, 0.5), t)


def tremor(rng: np.random.Generator, t: NDArray, amplitude: float,
           band_hz: tuple[float, float]) -> NDArray[np.float64]:
    """Tremor force (n, 2) N: a sinusoid per axis at one frequency drawn from ``band_hz``,
    random phases, amplitude slowly modulated between 70% and 100%."""
    freq = rng.uniform(*band_hz)
    phase = rng.uniform(0, 2 * np.pi, 3)
    envelope = 0.85 + 0.15 * np.sin(2 * np.pi * 0.3 * t + phase[2])
    return amplitude * envelope[:, None] * np.column_stack(
        [np.sin(2 * np.pi * freq * t + phase[0]), np.sin(2 * np.pi * freq * t + phase[1])])


class ImpedanceHand:
    """F = K (x_plan - x) + B (v_plan - v) + tremor, limited to |F| <= force_limit (N).

    Inputs are per-tick sequences: lists for one run, (n, B) arrays for B runs; after the
    last tick the plan's end is held. Stiffness (N/m) and damping (N*s/m) are floats, or
    (B,) arrays for B runs.
    """

    def __init__(self, plan: tuple[Any, Any, Any, Any], tremor_force: tuple[Any, Any],
                 stiffness: Any, damping: Any, force_limit: float | None = None,
                 ops: Any = ScalarOps) -> None:
        self._x1, self._x2, self._v1, self._v2 = plan
        self._w1, self._w2 = tremor_force
        self._n = len(self._x1)
        self.k = stiffness
        self.b = damping
        self.limit = force_limit
        self.ops = ops
        self._limit = None if force_limit is None else ops.const(force_limit)

    @classmethod
    def following(cls, pos: NDArray, vel: NDArray, shake: NDArray, stiffness: Any,
                  damping: Any, force_limit: float | None = None,
                  ops: Any = ScalarOps) -> ImpedanceHand:
        """The hand of a plan given as arrays: pos (m), vel (m/s) and the tremor force shake
        (N), each (n, 2) for one run, whose columns become lists (the float tick), or
        (n, B, 2) for B runs side by side, whose columns stay arrays (``ops`` ArrayOps)."""

        def columns(a: NDArray) -> tuple[Any, Any]:
            return (a[:, 0].tolist(), a[:, 1].tolist()) if a.ndim == 2 else (a[..., 0],
                                                                              a[..., 1])

        return cls((*columns(pos), *columns(vel)), columns(shake), stiffness, damping,
                   force_limit, ops)

    def force(self, i: int, x1: Any, x2: Any, v1: Any, v2: Any) -> tuple[Any, Any]:
        j = i if i < self._n else self._n - 1
        f1 = self.k * (self._x1[j] - x1) + self.b * (self._v1[j] - v1) + self._w1[j]
        f2 = self.k * (self._x2[j] - x2) + self.b * (self._v2[j] - v2) + self._w2[j]
        limit = self._limit
        if limit is not None:
            size = self.ops.sqrt(f1 * f1 + f2 * f2)
            scale = limit / self.ops.maximum(size, limit)
            f1, f2 = f1 * scale, f2 * scale
        return f1, f2


class ConstantForce:
    """A prescribed force per tick (N, world frame), whatever the handle does."""

    def __init__(self, f1: Any, f2: Any) -> None:
        self._f1, self._f2 = f1, f2
        self._n = len(f1)

    def force(self, i: int, x1: Any, x2: Any, v1: Any, v2: Any) -> tuple[Any, Any]:
        j = i if i < self._n else self._n - 1
        return self._f1[j], self._f2[j]

"""Property-based tests of the safety layer around the TNVIC (issue "Hardening", part 4).

Random schedules (lengths, theta paths with fast turns and reversals, sigma from 0 to large,
k by eq. 8 from random profiles within the bounds of ``files/profile.py``, or raw k above
k_max), random forces (up to and beyond f_max in any direction, tremor, sensor noise, dropped
NaN samples, inf and huge values) and random safety limits (within the bounds ``rlfd assist``
accepts) drive the controller alone (``TNVIC.step``) and the closed loop (``run_assisted``,
``run_assisted_batch`` with the ideal ``FakeRobot``, ``simulate_assisted`` with the simulated
robot). Properties:

* the applied stiffness (``control_table``) and the stored one (``run_arrays``) <= k_max;
* the commanded step <= max_speed * dt, from the start and across target jumps;
* no NaN / inf command reaches the robot, whatever the force, sigma, tau or k;
* where k < k_max and |F| <= f_max, the T-N deviation stays within 3 sigma (eq. 8);
* protective stops: force above trip, NaN force, command outside the workspace, each with
  its reason, at that tick, in the log and in ``run_events``;
* scalar and batch controllers agree.

Example counts: ``RLFD_FULL=1`` runs 2000 or more examples per property (default: CI counts,
see ``budget``: 50 to 300 a property, the fewest where an example costs most, ~0.1 s for the
3-sigma, scalar-vs-batch and simulated-robot properties); ``RLFD_EXAMPLES=N`` sets every
property to N. Profiles are derandomized and database-free, so CI runs are deterministic.

Tolerances (all derived, none fitted):

* speed: ``|dx| <= max_speed dt (1 + 1e-12) + 4 eps max(|x|)``. The second term is the
  rounding of the command itself: x_{i+1} = fl(x_i + step) is only known to half an ulp of
  |x|, which for |x| ~ 10 m and a 10 um step is 1e-10 of the step, far above 1e-12;
* deviation: the T-N components decouple (K is diagonal there), so within a stretch where
  theta and k are constant, xi_m = a^m xi_0 + (1 - a) sum_j a^(m - j) K^-1 R F_j, a convex
  combination: |xi_m| <= a^m |xi_0| + (1 - a^m) f_max / k exactly (no overshoot). Rounding:
  each tick adds a few eps of max(|g|, |e|), contracted by a per tick, so at most
  32 eps max(...) / (1 - a) in all, plus an absolute floor for subnormal values (FLOOR).
"""

from __future__ import annotations

import math
import os
from contextlib import nullcontext
from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, note, settings
from hypothesis import strategies as st

from rlfd_cli.control.safety import (
    FORCE_TRIP_FACTOR,
    STOP_FORCE_MISSING,
    STOP_FORCE_TRIP,
    STOP_NONE,
    STOP_OUTSIDE_WORKSPACE,
    SafetyLimits,
)
from rlfd_cli.control.tnvic import TNVIC, ControlTable, control_table
from rlfd_cli.files.task import load_task
from rlfd_cli.model.schedule import Schedule, stiffness
from rlfd_cli.sim.closed_loop import AssistLog, run_assisted, run_assisted_batch
from rlfd_cli.sim.scenarios import HOLD_TIME, simulate_assisted, worst_case_force
from rlfd_cli.tickmath import ArrayOps
from rlfd_cli.workflow.assisting import run_arrays, run_events
from sim_helpers import DT, SAMPLE_TASK, FakeRobot, make_schedule

EPS = float(np.finfo(float).eps)
#: Below the normal range (|x| < 2.2e-308) rounding is absolute, 2^-1075 per operation, so
#: relative tolerances get this floor (a 1e-313 N push occurs among random forces).
FLOOR = 16 * float(np.finfo(float).tiny)
INF_BOX = ((-math.inf, math.inf), (-math.inf, math.inf))

# -- example budgets --------------------------------------------------------------------------
FULL = os.environ.get("RLFD_FULL", "").strip() not in ("", "0")
_EXAMPLES = os.environ.get("RLFD_EXAMPLES", "").strip()


def budget(default: int, full: int = 2000) -> settings:
    """Deterministic, database-free settings: ``default`` examples in CI, ``full`` with
    RLFD_FULL=1, or RLFD_EXAMPLES for every property."""
    n = int(_EXAMPLES) if _EXAMPLES else (full if FULL else default)
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    print_blob=False,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# -- strategies -------------------------------------------------------------------------------
def log_uniform(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Floats spread evenly in log between lo and hi (inclusive), for quantities that span
    decades (stiffness, sigma, tau, limits)."""
    return st.floats(math.log(lo), math.log(hi)).map(lambda v: min(max(math.exp(v), lo), hi))


#: Profile bounds of files/profile.py: 0 < f_max <= 100 N, 0 < k_max <= 10 kN/m,
#: 5 ms <= tau <= 2 s (the open lower ends taken at 1e-3).
F_MAX = log_uniform(1e-3, 100.0)
K_MAX = log_uniform(1e-3, 1e4)
TAU = log_uniform(0.005, 2.0)
#: Learnt sigma from 0 (k = k_max by eq. 8) to far beyond any workspace.
SIGMA = st.one_of(st.just(0.0), log_uniform(1e-7, 1e2))


@dataclass(frozen=True)
class Case:
    """A random schedule. ``sigma`` (n, 2) m is the learnt sigma_t, sigma_n the stiffness
    came from by eq. 8 (NaN for a raw schedule); ``starts`` the first tick of each segment."""

    info: dict
    schedule: Schedule = field(repr=False)
    sigma: np.ndarray = field(repr=False)
    starts: tuple[int, ...] = field(repr=False)

    @property
    def n(self) -> int:
        return int(self.schedule.t.shape[0])

    @property
    def start(self) -> tuple[float, float]:
        return float(self.schedule.mu[0, 0]), float(self.schedule.mu[0, 1])


@st.composite
def schedules(draw, *, raw: bool | None = None, max_segments: int = 5, max_len: int = 400,
              tau_lengths: bool = False, max_ticks: int = 6000, extreme: bool = False) -> Case:
    """Piecewise schedules: each segment holds theta, turns it instantly by up to +-pi,
    reverses it (+-pi) or spins it (up to 60 rad/s); the target moves at up to 10 m/s (above
    any speed limit) and may jump by up to 0.2 m at a segment's start; sigma per axis and
    segment from 0 to 100 m. k by eq. 8 (``stiffness``), or raw k drawn up to 1000 k_max
    (and inf); ``extreme`` widens raw k to 1e-300..1e300 and tau down to 1 us.
    ``tau_lengths`` draws segment lengths as 0.05-8 tau, so some are held for > 5 tau."""
    f_max, k_max, tau = draw(F_MAX), draw(K_MAX), draw(TAU)
    if extreme:
        tau = draw(st.one_of(st.just(tau), log_uniform(1e-6, 2.0)))
    raw = draw(st.booleans()) if raw is None else raw
    raw_k = (st.one_of(log_uniform(1e-300, 1e300), st.just(math.inf)) if extreme else
             st.one_of(log_uniform(k_max * 1e-3, k_max * 1e3), st.just(math.inf)))
    n_seg = draw(st.integers(1, max_segments))
    theta = draw(st.floats(-10.0, 10.0))
    pos = np.array([draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.5, 0.5))])
    mus, thetas, sigmas, ks, starts, kinds = [], [], [], [], [], []
    total = 0
    for _ in range(n_seg):
        if tau_lengths:
            factor = draw(st.one_of(st.floats(0.05, 8.0), st.floats(5.5, 8.0)))
            length = max(1, round(factor * tau / DT))
        else:
            length = draw(st.integers(1, max_len))
        length = min(length, max_ticks - total)
        if length <= 0:
            break
        kind = draw(st.sampled_from(("hold", "turn", "reverse", "spin")))
        if kind == "turn":
            theta += draw(st.floats(-math.pi, math.pi))
        elif kind == "reverse":
            theta += draw(st.sampled_from((math.pi, -math.pi)))
        spin = draw(st.floats(-60.0, 60.0)) if kind == "spin" else 0.0
        seg_theta = theta + spin * DT * np.arange(length)
        theta = float(seg_theta[-1])
        jump = draw(st.one_of(st.just(0.0), st.floats(0.0, 0.2)))
        jump_dir = draw(st.floats(-math.pi, math.pi))
        speed = draw(st.one_of(st.just(0.0), log_uniform(1e-4, 10.0)))
        heading = draw(st.floats(-math.pi, math.pi))
        pos = pos + jump * np.array([math.cos(jump_dir), math.sin(jump_dir)])
        velocity = speed * np.array([math.cos(heading), math.sin(heading)])
        seg_mu = pos + velocity * DT * np.arange(length)[:, None]
        pos = seg_mu[-1] + velocity * DT
        sig = np.array([draw(SIGMA), draw(SIGMA)])
        if raw:
            k = np.array([draw(raw_k), draw(raw_k)])
            sig = np.full(2, np.nan)
        else:
            k = stiffness(sig, f_max, k_max)
        mus.append(seg_mu)
        thetas.append(seg_theta)
        sigmas.append(np.tile(sig, (length, 1)))
        ks.append(np.tile(k, (length, 1)))
        starts.append(total)
        kinds.append(kind)
        total += length
    k = np.vstack(ks)
    with np.errstate(all="ignore"):  # make_schedule's informative sigma may overflow
        sched = make_schedule(np.vstack(mus), np.concatenate(thetas), k[:, 0], k[:, 1],
                              tau=tau, f_max=f_max, k_max=k_max)
    info = {"n": total, "f_max": f_max, "k_max": k_max, "tau": tau, "raw": raw,
            "segments": list(zip(starts, kinds, strict=True)),
            "k_range": (float(k.min()), float(k.max()))}
    return Case(info, sched, np.vstack(sigmas), tuple(starts))


@dataclass(frozen=True)
class Forces:
    """A force table (m, 2) N, world frame, with the parameters it came from."""

    info: dict
    f: np.ndarray = field(repr=False)


EXTREME_VALUES = (math.nan, math.inf, -math.inf, 1e300, -1e300, 1e154, 1e20)


@st.composite
def force_tables(draw, m: int, starts: tuple[int, ...], f_max: float, *,
                 within_f_max: bool = False, extremes: bool = True,
                 trip: float | None = None, theta: np.ndarray | None = None) -> Forces:
    """Per segment a constant push of 0-3 f_max (0-1 with ``within_f_max``) in any direction,
    plus tremor (2-12 Hz, up to 5 N per axis), white sensor noise (up to 1 N), then with
    ``within_f_max`` scaled down to |F| <= f_max (as the simulated patient's force is);
    ``extremes``: a dropped (NaN) sample and scattered NaN / inf / huge values. Magnitudes
    within 1e-6 of ``trip`` are moved 1% below it (the check's own rounding is 1e-16).
    With ``theta`` (the schedule's, per tick) a push may be exactly f_max along +-T or +-N
    at its segment's start, the worst case of eq. 8's design rule."""
    seed = draw(st.integers(0, 2**32 - 1))
    top = 1.0 if within_f_max else 3.0
    bounds = [*starts, m]
    pushes = []
    for a in starts:
        if theta is not None and draw(st.booleans()):
            quarter = draw(st.integers(0, 3))
            pushes.append((1.0, float(theta[a]) + quarter * math.pi / 2))
        else:
            pushes.append((draw(st.floats(0.0, top)), draw(st.floats(-math.pi, math.pi))))
    constant = draw(st.booleans())
    tremor_amp = 0.0 if constant else draw(st.floats(0.0, 5.0))
    tremor_hz = draw(st.floats(2.0, 12.0))
    noise = 0.0 if constant else draw(st.floats(0.0, 1.0))
    rng = np.random.default_rng(seed)
    f = np.zeros((m, 2))
    for (a, b), (frac, angle) in zip(pairwise(bounds), pushes, strict=True):
        f[a:b] = frac * f_max * np.array([math.cos(angle), math.sin(angle)])
    t = np.arange(m) * DT
    phase = rng.uniform(0.0, 2 * math.pi, 2)
    f += tremor_amp * np.sin(2 * math.pi * tremor_hz * t[:, None] + phase)
    f += rng.normal(0.0, noise, (m, 2)) if noise > 0 else 0.0
    if within_f_max:
        size = np.hypot(f[:, 0], f[:, 1])
        f *= (f_max / np.maximum(size, f_max))[:, None]
    info = {"seed": seed, "pushes": pushes, "constant": constant, "tremor_n": tremor_amp,
            "tremor_hz": tremor_hz, "noise_n": noise}
    if extremes:
        drop = draw(st.one_of(st.none(), st.integers(0, m - 1)))
        rate = draw(st.sampled_from((0.0, 0.0, 1e-3, 1e-2)))
        if drop is not None:
            f[drop, draw(st.integers(0, 1))] = math.nan
        hits = np.flatnonzero(rng.random(m) < rate)
        if hits.size:
            f[hits, rng.integers(0, 2, hits.size)] = rng.choice(EXTREME_VALUES, hits.size)
        info.update(drop=drop, extreme_rate=rate, extreme_ticks=hits[:5].tolist())
    if trip is not None:
        with np.errstate(invalid="ignore"):
            size = np.hypot(f[:, 0], f[:, 1])
            near = np.abs(size - trip) <= 1e-6 * trip
        f[near] *= 0.99
    return Forces(info, f)


@st.composite
def workspaces(draw, start: tuple[float, float]):
    """None (unbounded) or a box around the start, 10 um to 1 m to each side; sometimes the
    start itself is outside (by up to 1 mm)."""
    if draw(st.booleans()):
        return INF_BOX
    box = []
    for axis in (0, 1):
        lo = start[axis] - draw(log_uniform(1e-5, 1.0))
        hi = start[axis] + draw(log_uniform(1e-5, 1.0))
        box.append((lo, hi))
    if draw(st.integers(0, 9)) == 0:  # start outside: the first command is refused
        axis = draw(st.integers(0, 1))
        shift = draw(st.floats(1e-6, 1e-3))
        lo, hi = box[axis]
        box[axis] = (start[axis] + shift, hi + shift + 1.0)
    return (box[0], box[1])


@st.composite
def safety_limits(draw, k_max: float, f_max: float, start: tuple[float, float]):
    """Limits within what ``rlfd assist`` accepts: max_speed 0.01-5 m/s, a rise limit off or
    >= 1 N/m/s, a force trip >= 0.1 N (absolute, or 0.3-5 f_max), a random workspace."""
    max_speed = draw(log_uniform(0.01, 5.0))
    rise = draw(st.one_of(st.none(), log_uniform(1.0, 1e7)))
    trip = draw(st.one_of(log_uniform(0.1, 1e3),
                          st.floats(0.3, 5.0).map(lambda a: max(0.1, a * f_max))))
    ws = draw(workspaces(start))
    return SafetyLimits(k_max=k_max, max_speed=max_speed, stiffness_rise_limit=rise,
                        force_trip=trip, workspace=ws)


# -- helpers ----------------------------------------------------------------------------------
def drive(ctrl: TNVIC, forces: np.ndarray) -> dict[str, np.ndarray]:
    """Step the controller alone; per tick the command, the state e and both checks."""
    rows = []
    for f1, f2 in forces.tolist():
        x1, x2, force_ok, command_ok = ctrl.step(0.0, 0.0, f1, f2)
        rows.append((x1, x2, ctrl.e1, ctrl.e2, force_ok, command_ok))
    a = np.array(rows, dtype=float).reshape(-1, 6)
    return {"x": a[:, :2], "e": a[:, 2:4], "force_ok": a[:, 4] == 1, "command_ok": a[:, 5] == 1}


def per_tick(table: ControlTable, m: int, values: np.ndarray) -> np.ndarray:
    """A schedule array read the controller's way over m ticks (the last value held)."""
    return values[np.minimum(np.arange(m), table.t.shape[0] - 1)]


def speed_violations(cmds: np.ndarray, start: tuple[float, float], step_max: float):
    """Indices of commanded steps above max_speed dt (see the module docstring for the
    tolerance); the first step is from the start command (mu[0])."""
    path = np.vstack([np.asarray(start, dtype=float), cmds])
    with np.errstate(all="ignore"):
        step = np.hypot(*np.diff(path, axis=0).T)
        size = np.maximum(np.abs(path[1:]).max(axis=1), np.abs(path[:-1]).max(axis=1))
        tol = step_max * (1 + 1e-12) + 4 * EPS * size
        finite = np.isfinite(path[1:]).all(axis=1) & np.isfinite(path[:-1]).all(axis=1)
    return np.flatnonzero(finite & ~(step <= tol)), step, tol


def assert_speed_limited(cmds, start, step_max) -> None:
    bad, step, tol = speed_violations(cmds, start, step_max)
    assert bad.size == 0, (f"{bad.size} steps above max_speed*dt={step_max!r}: tick "
                           f"{bad[0]} step {step[bad[0]]!r} > {tol[bad[0]]!r}")


def outside(x: np.ndarray, workspace) -> np.ndarray:
    """Commands (m, 2) outside the closed workspace box; NaN counts as outside."""
    (lo1, hi1), (lo2, hi2) = workspace
    with np.errstate(invalid="ignore"):
        inside = (lo1 <= x[:, 0]) & (x[:, 0] <= hi1) & (lo2 <= x[:, 1]) & (x[:, 1] <= hi2)
    return ~inside


def expected_stop(case: Case, lim: SafetyLimits, forces: np.ndarray) -> tuple[int, str]:
    """The tick and reason the run must stop at: the first tick whose force is NaN
    (force_missing) or above the trip (force_trip), both from the force table alone, or
    whose command leaves the workspace (from a fresh controller), whichever is first; the
    force check wins a tie. (len(forces), none) if nothing fails."""
    m = forces.shape[0]
    missing = np.isnan(forces).any(axis=1)
    with np.errstate(invalid="ignore"):
        above = np.hypot(forces[:, 0], forces[:, 1]) > lim.force_trip
    bad = np.flatnonzero(missing | above)
    i_force = int(bad[0]) if bad.size else m
    run = drive(TNVIC(control_table(case.schedule, lim), lim), forces[:i_force + 1])
    out = np.flatnonzero(outside(run["x"], lim.workspace))
    i_ws = int(out[0]) if out.size else m
    if i_force >= m and i_ws >= m:
        return m, STOP_NONE
    if i_force <= i_ws:
        return i_force, STOP_FORCE_MISSING if missing[i_force] else STOP_FORCE_TRIP
    return i_ws, STOP_OUTSIDE_WORKSPACE


def assert_stop_recorded(log: AssistLog, table: ControlTable, lim: SafetyLimits,
                         tick: int, reason: str, force: np.ndarray | None) -> None:
    """The log ends at ``tick`` with ``reason``; run_events has the matching stop event."""
    assert log.stop_reason == reason
    assert log.t.shape == (tick,)
    for key in ("position", "command", "force", "e"):
        assert getattr(log, key).shape == (tick, 2), key
    events = run_events(log, table, lim)
    stops = [e for e in events if e["kind"] == "protective_stop"]
    if reason == STOP_NONE:
        assert log.stop_time is None and log.stop_force is None and stops == []
        return
    assert log.stop_time == tick * DT
    assert len(stops) == 1
    (stop,) = stops
    assert stop["reason"] == reason
    assert stop["t_s"] == tick * DT
    if force is not None:
        np.testing.assert_array_equal(log.stop_force, force)
        # Non-finite values are stored as null (strict JSON).
        assert stop["force_n"] == [v if math.isfinite(v) else None for v in force.tolist()]
    if reason == STOP_FORCE_MISSING:
        assert any(v is None for v in stop["force_n"])
    elif reason == STOP_FORCE_TRIP:  # (the check compares f1^2 + f2^2: 1e-12 for rounding)
        assert math.hypot(*log.stop_force) > lim.force_trip * (1 - 1e-12)
    else:
        assert math.hypot(*log.stop_force) <= lim.force_trip * (1 + 1e-12)


def assert_logged_commands_safe(log: AssistLog, start, lim: SafetyLimits, dt: float) -> None:
    """What reached the robot: finite, inside the workspace, speed-limited from the start."""
    assert np.isfinite(log.command).all()
    assert not outside(log.command, lim.workspace).any()
    assert_speed_limited(log.command, start, lim.max_speed * dt)


# -- 1. stiffness never above k_max -----------------------------------------------------------
@pytest.mark.slow
@budget(300, 3000)
@given(case=schedules(), rise=st.one_of(st.none(), log_uniform(1.0, 1e7)),
       extra=st.integers(0, 1500))
def test_applied_and_stored_stiffness_never_exceed_k_max(case, rise, extra):
    sched = case.schedule
    k_max = sched.k_max
    lim = SafetyLimits(k_max=k_max, stiffness_rise_limit=rise)
    table = control_table(sched, lim)
    for axis, k, applied in (("t", sched.k_t, table.k_t), ("n", sched.k_n, table.k_n)):
        assert np.all(applied <= k_max), axis
        assert np.all(applied > 0), axis
        # Never softer than the learnt (capped) schedule.
        assert np.all(applied >= np.minimum(k, k_max)), axis
        capped = [e for e in table.events if e["kind"] == "stiffness_capped"
                  and e["axis"] == axis]
        assert len(capped) == int(np.any(k > k_max)), axis
        if capped:
            assert capped[0]["ticks"] == int(np.sum(k > k_max))
            assert capped[0]["max_learnt_n_per_m"] == float(k.max())
        if rise is not None:  # rises no faster than the limit (after the cap)
            assert np.all(np.diff(applied) <= rise * DT * (1 + 1e-9) + 1e-9 * k_max), axis
    # What a run of n + extra ticks would store (the final values held after the end).
    m = case.n + extra
    zeros = np.zeros((m, 2))
    log = AssistLog(np.arange(m) * DT, zeros, zeros, zeros, zeros)
    arrays = run_arrays(log, table)
    assert arrays["k_t"].shape == arrays["k_n"].shape == (m,)
    assert np.all(arrays["k_t"] <= k_max) and np.all(arrays["k_n"] <= k_max)


# -- 2. the controller alone: speed limit, finite commands, fail-safe checks ------------------
@pytest.mark.slow
@budget(200)
@given(data=st.data())
def test_controller_alone_limits_speed_and_never_reports_a_bad_command_ok(data):
    case = data.draw(schedules(extreme=True), label="schedule")
    lim = data.draw(safety_limits(case.schedule.k_max, case.schedule.f_max, case.start),
                    label="limits")
    m = case.n + data.draw(st.integers(0, 300), label="ticks after the end")
    forces = data.draw(force_tables(m, case.starts, case.schedule.f_max,
                                    trip=lim.force_trip), label="forces")
    table = control_table(case.schedule, lim)
    run = drive(TNVIC(table, lim), forces.f)
    x, ok = run["x"], run["force_ok"] & run["command_ok"]
    finite = np.isfinite(x).all(axis=1)
    note(f"first non-finite command: {np.flatnonzero(~finite)[:1]}")
    event(f"non-finite commands: {not finite.all()}")
    event(f"checks failed at some tick: {not ok.all()}")
    steps = speed_violations(x, case.start, 0.0)[1]
    event(f"speed limit active: {bool(np.any(steps >= lim.max_speed * DT * (1 - 1e-9)))}")
    # Every step between finite commands is speed-limited, from mu[0] on, jumps included.
    assert_speed_limited(x, case.start, lim.max_speed * DT)
    # A command the checks pass is finite and inside the workspace.
    assert finite[ok].all()
    assert not outside(x[ok], lim.workspace).any()
    # Force check: False exactly for NaN or |F| above the trip (inf included).
    with np.errstate(invalid="ignore"):
        bad_force = np.isnan(forces.f).any(axis=1) | (
            np.hypot(forces.f[:, 0], forces.f[:, 1]) > lim.force_trip)
    np.testing.assert_array_equal(run["force_ok"], ~bad_force)
    np.testing.assert_array_equal(run["command_ok"], ~outside(x, lim.workspace))
    # Fail-safe latch: once a command is not finite, no later command is passed as OK.
    if not finite.all():
        first = int(np.flatnonzero(~finite)[0])
        assert not run["command_ok"][first:].any()
    # Finite forces of at most 1 MN (k >= 1e-300, any tau) keep every command finite.
    moderate = np.isfinite(forces.f).all(axis=1) & (np.abs(forces.f).max(axis=1) <= 1e6)
    upto = int(np.argmin(moderate)) if not moderate.all() else m
    assert finite[:upto].all()


# -- 3. the closed loop, one run (ideal robot): what reaches the robot, and the stops ---------
@pytest.mark.slow
@budget(200)
@given(data=st.data())
def test_scalar_closed_loop_commands_are_safe_and_stops_recorded(data):
    case = data.draw(schedules(), label="schedule")
    sched = case.schedule
    lim = data.draw(safety_limits(sched.k_max, sched.f_max, case.start), label="limits")
    m = case.n + data.draw(st.integers(0, 300), label="ticks after the end")
    forces = data.draw(force_tables(m, case.starts, sched.f_max, trip=lim.force_trip),
                       label="forces")
    table = control_table(sched, lim)
    robot = FakeRobot(forces.f, case.start)
    log = run_assisted(robot, TNVIC(table, lim), m)
    tick, reason = expected_stop(case, lim, forces.f)
    note(f"expected stop at {tick}: {reason}")
    event(f"stop: {reason}")
    # Every value passed to command(): finite, inside the workspace, speed-limited.
    cmds = np.array(robot.commands, dtype=float).reshape(-1, 2)
    assert np.isfinite(cmds).all()
    assert not outside(cmds, lim.workspace).any()
    assert_speed_limited(cmds, case.start, lim.max_speed * DT)
    np.testing.assert_array_equal(cmds, log.command)
    # The run ends at the failing tick: nothing commanded or ticked at or after it.
    assert len(robot.commands) == robot.ticks == tick
    assert robot.stops == (reason != STOP_NONE)
    assert_stop_recorded(log, table, lim, tick, reason,
                         forces.f[tick] if reason != STOP_NONE else None)
    assert_logged_commands_safe(log, case.start, lim, DT)
    arrays = run_arrays(log, table)
    assert np.all(arrays["k_t"] <= sched.k_max) and np.all(arrays["k_n"] <= sched.k_max)


# -- 4. the closed loop, several runs side by side --------------------------------------------
@pytest.mark.slow
@budget(100)
@given(data=st.data())
def test_batch_closed_loop_matches_scalar_runs_and_records_each_stop(data):
    case = data.draw(schedules(max_len=250), label="schedule")
    sched = case.schedule
    lim = data.draw(safety_limits(sched.k_max, sched.f_max, case.start), label="limits")
    m = case.n + data.draw(st.integers(0, 200), label="ticks after the end")
    batch = data.draw(st.integers(2, 4), label="batch")
    tables = [data.draw(force_tables(m, case.starts, sched.f_max, trip=lim.force_trip),
                        label=f"forces {b}") for b in range(batch)]
    forces = np.stack([f.f for f in tables], axis=1)
    table = control_table(sched, lim)
    robot = FakeRobot(forces, case.start)
    logs = run_assisted_batch(robot, TNVIC(table, lim, ops=ArrayOps, batch=batch), m, batch)
    assert len(logs) == batch
    event("stops: " + ",".join(sorted({log.stop_reason for log in logs})))
    for b, log in enumerate(logs):
        tick, reason = expected_stop(case, lim, forces[:, b])
        assert_stop_recorded(log, table, lim, tick, reason,
                             forces[tick, b] if reason != STOP_NONE else None)
        assert_logged_commands_safe(log, case.start, lim, DT)
        # What the robot was sent for this run while it was running.
        sent = np.array([(c1[b], c2[b]) for c1, c2 in robot.commands[:tick]]).reshape(-1, 2)
        np.testing.assert_array_equal(sent, log.command)
        # The same run alone through the scalar loop: the same log, the same events.
        alone = run_assisted(FakeRobot(forces[:, b], case.start), TNVIC(table, lim), m)
        assert alone.stop_reason == log.stop_reason and alone.stop_time == log.stop_time
        for key in ("t", "position", "command", "force", "e"):
            np.testing.assert_allclose(getattr(log, key), getattr(alone, key), rtol=1e-12,
                                       atol=1e-15, err_msg=f"run {b} {key}")
        assert run_events(log, table, lim) == run_events(alone, table, lim)
    # The loop reads until every run has stopped (the tick after the last stop), then ends.
    if all(log.stop_reason != STOP_NONE for log in logs):
        assert robot.reads == max(log.t.shape[0] for log in logs) + 1
    else:
        assert robot.reads == m


# -- 5. eq. 8's design rule: within f_max the deviation stays within 3 sigma ------------------
def tn(theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    """World (m, 2) -> tangent-normal by eq. 7, per tick."""
    c, s = np.cos(theta), np.sin(theta)
    return np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]])


@pytest.mark.slow
@budget(75)
@given(data=st.data())
def test_deviation_within_3_sigma_where_k_below_k_max_and_force_within_f_max(data):
    case = data.draw(schedules(raw=False, tau_lengths=True), label="schedule")
    sched = case.schedule
    f_max, k_max, tau = sched.f_max, sched.k_max, sched.tau
    rise = data.draw(st.one_of(st.none(), log_uniform(1.0, 1e7)), label="rise limit")
    lim = SafetyLimits(k_max=k_max, max_speed=data.draw(log_uniform(0.01, 5.0)),
                       stiffness_rise_limit=rise, force_trip=FORCE_TRIP_FACTOR * f_max)
    m = case.n + data.draw(st.integers(0, 300), label="ticks after the end")
    forces = data.draw(force_tables(m, case.starts, f_max, within_f_max=True,
                                    extremes=False, theta=sched.theta), label="forces")
    f = forces.f
    assert np.all(np.hypot(f[:, 0], f[:, 1]) <= f_max * (1 + 4 * EPS))
    table = control_table(sched, lim)
    run = drive(TNVIC(table, lim), f)
    e = run["e"]
    theta = per_tick(table, m, table.theta)
    k = np.column_stack([per_tick(table, m, table.k_t), per_tick(table, m, table.k_n)])
    sigma = per_tick(table, m, case.sigma)
    alpha = math.exp(-DT / tau)
    # Stretches where theta and k are constant: window start s and steps into it.
    new = np.ones(m, dtype=bool)
    new[1:] = (theta[1:] != theta[:-1]) | (k[1:] != k[:-1]).any(axis=1)
    s = np.flatnonzero(new)[np.cumsum(new) - 1]
    steps = np.arange(m) - s + 1
    e_before = np.vstack([np.zeros((1, 2)), e[:-1]])[s]  # the state entering the window
    xi0 = tn(theta, e_before)
    xi = tn(theta, e)
    decay = np.power(alpha, steps)[:, None]
    reach = f_max / k  # the largest steady |xi| a force within f_max can give
    # Rounding is relative to the whole vector (a rotation mixes the axes), so per tick.
    scale = np.maximum(np.maximum(np.abs(xi0), reach), np.abs(xi)).max(axis=1)[:, None]
    tol = 32 * EPS * scale / (1 - alpha) + steps[:, None] * EPS * np.abs(xi0) + FLOOR
    bound = decay * np.abs(xi0) + (1 - decay) * reach
    over = np.abs(xi) > bound + tol
    assert not over.any(), f"ticks {np.argwhere(over)[:3].tolist()} above the bound"
    # Eq. 8 (with the cap and the rise limit): where k < k_max, f_max / k <= 3 sigma.
    free = k < k_max
    assert np.all(reach[free] <= 3 * sigma[free] * (1 + 8 * EPS))
    # Hence, held > 5 tau in a constant stretch, |xi| <= 3 sigma + exp(-5) |xi_0|.
    held = free & (steps[:, None] * DT > 5 * tau)
    limit = 3 * sigma + math.exp(-5) * np.abs(xi0) + tol
    assert np.all(np.abs(xi)[held] <= limit[held])
    note(f"ticks held > 5 tau with k < k_max: {int(held.sum())}")
    event(f"some axis held > 5 tau with k < k_max: {bool(held.any())}")
    event(f"closest to 3 sigma after 5 tau: {_bucket(held, np.abs(xi), 3 * sigma)}")
    # No overshoot: every tick moves xi exactly the fraction 1 - a of the way from where it
    # was (in this tick's frame) to g = K^-1 R F: xi - g = a (xi_prev - g), so a held force
    # is approached monotonically from either side and never passed.
    g = tn(theta, f) / k
    prev = tn(theta, np.vstack([np.zeros((1, 2)), e[:-1]]))
    size = np.maximum(np.maximum(np.abs(g), np.abs(prev)), np.abs(xi)).max(axis=1)[:, None]
    assert np.all(np.abs((xi - g) - alpha * (prev - g)) <= 16 * EPS * size + FLOOR)
    # The same through the closed loop (ideal robot): the stored deviation and stiffness.
    log = run_assisted(FakeRobot(f, case.start), TNVIC(table, lim), m)
    assert log.stop_reason == STOP_NONE and log.t.shape == (m,)
    arrays = run_arrays(log, table)
    np.testing.assert_array_equal(log.e, e)
    np.testing.assert_allclose(arrays["deviation"], xi, rtol=0,
                               atol=4 * EPS * float(np.abs(e).max(initial=0.0)) + FLOOR)
    assert not (np.abs(arrays["deviation"]) > bound + tol + 4 * EPS * np.abs(xi)).any()
    assert np.all(arrays["k_t"] <= k_max) and np.all(arrays["k_n"] <= k_max)


def _bucket(mask, value, limit) -> str:
    """How close |xi| came to 3 sigma where held (for --hypothesis-show-statistics)."""
    if not mask.any():
        return "n/a"
    ratio = float(np.max(value[mask] / limit[mask]))
    return ">0.99" if ratio > 0.99 else ">0.5" if ratio > 0.5 else "<=0.5"


# -- 6. scalar and batch controllers agree ----------------------------------------------------
@pytest.mark.slow
@budget(100)
@given(data=st.data())
def test_scalar_and_batch_controllers_agree(data):
    case = data.draw(schedules(extreme=data.draw(st.booleans(), label="extreme"),
                               max_len=300), label="schedule")
    sched = case.schedule
    lim = data.draw(safety_limits(sched.k_max, sched.f_max, case.start), label="limits")
    m = case.n + data.draw(st.integers(0, 200), label="ticks after the end")
    batch = data.draw(st.integers(1, 4), label="batch")
    forces = np.stack([data.draw(force_tables(m, case.starts, sched.f_max),
                                 label=f"forces {b}").f for b in range(batch)], axis=1)
    table = control_table(sched, lim)
    together = TNVIC(table, lim, ops=ArrayOps, batch=batch)
    rows = []
    with np.errstate(all="ignore"):  # NaN / inf / overflow are part of the input here
        for i in range(m):
            x1, x2, fo, co = together.step(0.0, 0.0, forces[i, :, 0].copy(),
                                           forces[i, :, 1].copy())
            rows.append(np.stack([x1, x2, together.e1, together.e2, fo, co], axis=-1))
    got = np.array(rows)  # (m, B, 6)
    for b in range(batch):
        alone = drive(TNVIC(table, lim), forces[:, b])
        want = np.column_stack([alone["x"], alone["e"], alone["force_ok"], alone["command_ok"]])
        np.testing.assert_array_equal(got[:, b, 4:], want[:, 4:], err_msg=f"checks, run {b}")
        np.testing.assert_allclose(got[:, b, :4], want[:, :4], rtol=1e-12, atol=1e-15,
                                   equal_nan=True, err_msg=f"run {b}")


# -- 7. the simulated robot in the loop -------------------------------------------------------
TASK = load_task(SAMPLE_TASK).task


@st.composite
def worst_case_forces(draw, f_max: float):
    """(F_T, F_N) per run: 0-3 f_max in any T-N direction, or a NaN / inf component."""
    if draw(st.integers(0, 7)) == 0:
        bad = draw(st.sampled_from((math.nan, math.inf, -math.inf)))
        return (bad, 0.0) if draw(st.booleans()) else (1.0, bad)
    size = draw(st.floats(0.0, 3.0)) * f_max
    angle = draw(st.floats(-math.pi, math.pi))
    return (size * math.cos(angle), size * math.sin(angle))


@pytest.mark.slow
@budget(50)
@given(data=st.data())
def test_simulated_robot_closed_loop_is_safe_scalar_and_side_by_side(data):
    case = data.draw(schedules(max_segments=3, max_len=150), label="schedule")
    sched = case.schedule
    lim = data.draw(safety_limits(sched.k_max, sched.f_max, case.start), label="limits")
    runs = data.draw(st.integers(1, 3), label="runs")
    seed = data.draw(st.integers(0, 2**16), label="seed")
    worst = None
    if data.draw(st.booleans(), label="worst case"):
        worst = [data.draw(worst_case_forces(sched.f_max), label=f"F_TN {r}")
                 for r in range(runs)]
    table = control_table(sched, lim)
    n = table.t.shape[0] + round(HOLD_TIME / DT)
    bad = worst is not None and not np.isfinite(worst).all()
    # An inf push: the world force is c inf - s 0, or NaN where a component is 0 * inf.
    with np.errstate(all="ignore") if bad else nullcontext():
        world = [] if worst is None else [
            np.array(worst_case_force(table, 1, *w)).ravel() for w in worst]
        alone = simulate_assisted(table, lim, TASK, sched.f_max, seed, list(range(runs)),
                                  worst_case=worst, side_by_side=False)
        together = simulate_assisted(table, lim, TASK, sched.f_max, seed, list(range(runs)),
                                     worst_case=worst, side_by_side=True)
    event("stops: " + ",".join(sorted({log.stop_reason for log in alone})))
    for r, (one, many) in enumerate(zip(alone, together, strict=True)):
        for log in (one, many):
            tick = log.t.shape[0]
            assert tick <= n
            # The speed limit is measured from the handle, where the run starts.
            handle = tuple(log.position[0]) if tick else case.start
            assert_logged_commands_safe(log, handle, lim, DT)
            assert_stop_recorded(log, table, lim, tick, log.stop_reason,
                                 None if log.stop_reason == STOP_NONE else
                                 np.asarray(log.stop_force))
            if log.stop_reason == STOP_NONE:
                assert tick == n
            arrays = run_arrays(log, table)
            assert np.all(arrays["k_t"] <= sched.k_max)
            assert np.all(arrays["k_n"] <= sched.k_max)
            assert np.isfinite(arrays["deviation"]).all()
        if worst is not None and not np.isfinite(world[r]).all():
            # The sensor reads 0 at tick 0, then the bad value: a stop at tick 1 (unless the
            # first command already left the workspace).
            expect = STOP_FORCE_MISSING if np.isnan(world[r]).any() else STOP_FORCE_TRIP
            assert (one.stop_reason, one.t.shape[0]) in ((expect, 1),
                                                         (STOP_OUTSIDE_WORKSPACE, 0))
        assert one.stop_reason == many.stop_reason, r
        assert one.t.shape == many.t.shape, r
        for key in ("position", "command", "force", "e"):
            np.testing.assert_allclose(getattr(many, key), getattr(one, key), rtol=0,
                                       atol=1e-9, err_msg=f"run {r} {key}")


# -- 8. found: the side-by-side loop sends stopped runs' commands to the robot ----------------
def _two_runs_one_stops(kind: str):
    """Two runs on a 2-tick still schedule at (0.1, 0.1): run 0 stops at tick 0 (a NaN
    force, or a push out of a 1 um workspace), run 1 runs on."""
    sched = make_schedule(np.full((2, 2), 0.1), 0.0, 1000.0, 1000.0)
    forces = np.zeros((2, 2, 2))
    if kind == "nan":
        forces[0, 0] = (math.nan, 0.0)
        lim = SafetyLimits(k_max=1800.0)
    else:
        forces[:, 0] = (10.0, 0.0)
        lim = SafetyLimits(k_max=1800.0, workspace=((0.0, 0.1 + 1e-6), (0.0, 1.0)))
    robot = FakeRobot(forces, (0.1, 0.1))
    table = control_table(sched, lim)
    logs = run_assisted_batch(robot, TNVIC(table, lim, ops=ArrayOps, batch=2), 2, 2)
    return robot, logs, lim


@pytest.mark.parametrize("kind", ["nan", "workspace"])
def test_batch_loop_never_sends_a_stopped_runs_command(kind):
    robot, logs, lim = _two_runs_one_stops(kind)
    expected = STOP_FORCE_MISSING if kind == "nan" else STOP_OUTSIDE_WORKSPACE
    assert [log.stop_reason for log in logs] == [expected, STOP_NONE]
    assert [log.t.shape[0] for log in logs] == [0, 2]
    sent = np.array([np.column_stack([c1, c2]) for c1, c2 in robot.commands])  # (2, B, 2)
    assert sent.shape == (2, 2, 2)
    assert np.isfinite(sent).all()
    assert not outside(sent.reshape(-1, 2), lim.workspace).any()

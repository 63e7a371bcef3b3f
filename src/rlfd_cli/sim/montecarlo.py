"""The Monte Carlo check's simulation: many runs side by side, each scored on the task.

:func:`simulate_chunk` runs the closed loop for a list of run indices on the batch (array)
path, pushes and patients in one batch (one hand model, see :func:`hand_inputs`), and
returns per-run numbers only (clearance to each wall, passages, goal, largest deviation
in sigma units measured on the robot, the energy audit) plus every run's path subsampled
for the envelope figure. Pure computation, no I/O: the workflow
(:mod:`rlfd_cli.workflow.checking`) spreads chunks over processes.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.control.energy import TankSettings, energy_audit, make_controller
from rlfd_cli.control.safety import SafetyLimits
from rlfd_cli.control.tnvic import ControlTable
from rlfd_cli.geometry import min_clearance_batch, wall_direction
from rlfd_cli.polyline import path_distance
from rlfd_cli.robot.loop import BatchPaths, logged_state, run_paths_alone, run_paths_batch
from rlfd_cli.sim.people import ImpedanceHand, PatientStyle, patient_intention
from rlfd_cli.sim.pushes import Push, draw_push, push_force, push_tremor
from rlfd_cli.sim.robot import RobotParameters, SimulatedRobot, sensor_noise, simulated_robot
from rlfd_cli.sim.scenarios import run_rng, run_ticks, start_position
from rlfd_cli.tickmath import ArrayOps, ScalarOps, on_arrays

FloatArray = NDArray[np.float64]

#: Every this many ticks a path is kept for the envelope figure (10 ms at 1 kHz).
PATH_EVERY = 10
#: Time block (ticks) of the scoring, to bound its memory and stay in cache.
BLOCK = 1024
#: Ticks per piece of the scoring's per-tick terms (their temporaries stay in the cache).
PIECE = 128
#: Ticks per block of the per-tick series' rows (:class:`RowBlocks`): the 8 buffers
#: (ROW_BLOCK, B) take 8 MB at 500 runs. 128-1024 measured alike within the noise of a busy
#: machine in the tick loop (docs/check-speed.md).
ROW_BLOCK = 256
#: Time block (ticks) of the wall scoring's bounds: short, so that only the few blocks near
#: a run's closest approach are scored exactly.
WALL_BLOCK = 128
#: Slack (m) of the bounds that skip blocks far from a gap: far above rounding (~1e-17 m).
BOUND_MARGIN = 1e-9


@dataclass
class ChunkResult:
    """Per-run results of some runs, in the order of ``indices``. Lengths m, energies J.

    clearance (B, G) smallest clearance to each gap's wall; passage (B, G) first passage
    through each opening (step index + fraction, inf if never); final_distance (B,) to B;
    dev_sigma (B,) largest |xi| / sigma over both TN axes, measured on the robot position
    against the target the controller read (mu(t), or mu(s) at the phase on the progress
    reference); dev_sigma_free (B,) the same where k < k_max; audit energies (B,) each;
    stop reasons; paths (n / PATH_EVERY, B, 2) float32.
    """

    indices: list[int]
    pushes: list[Push]
    clearance: FloatArray
    passage: FloatArray
    final_distance: FloatArray
    dev_sigma: FloatArray
    dev_sigma_free: FloatArray
    audit: dict[str, FloatArray]
    reasons: list[str]
    paths: NDArray[np.float32]
    mean_k: FloatArray  # (B,) N/m, applied stiffness averaged over ticks and axes
    rms_dev: FloatArray  # (B,) m, RMS of the robot's deviation from mu(t) (the clock's)
    rms_path_dev: FloatArray  # (B,) m, RMS distance of the robot to the mean path in space
    # (sampled every 100 ms)


@contextlib.contextmanager
def small_pages() -> Iterator[None]:
    """Numpy's large arrays on ordinary pages while inside (restored after). By default
    numpy asks Linux for transparent huge pages for every array of 4 MB and more; a fresh
    worker process's first touch of its ~1 GB of (n, B) series and logs then waits on the
    kernel's compaction (measured: 0.66-1.23 s for 13 x 64 MB against 0.31 s on 4 kB pages;
    passes over memory already touched cost the same either way). Only where memory comes
    from changes, never a value."""
    multiarray = getattr(getattr(np, "_core", None), "multiarray", None)
    setter = getattr(multiarray, "_set_madvise_hugepage", None)
    if setter is None:
        yield
        return
    before = setter(False)
    try:
        yield
    finally:
        setter(before)


def n_ticks(table: ControlTable, params: RobotParameters) -> int:
    """Ticks of one run (:func:`rlfd_cli.sim.scenarios.run_ticks`)."""
    return run_ticks(table, params)


def _per_tick(array: FloatArray, n: int) -> FloatArray:
    return array[np.minimum(np.arange(n), array.shape[0] - 1)]


def scenario_inputs(table: ControlTable, task: Any, f_max: float, seed: int, index: int,
                    style: PatientStyle, params: RobotParameters,
                    frame: tuple[FloatArray, FloatArray, FloatArray] | None = None):
    """The draws of run ``index``: (push, person arrays, noise (n1, n2), start (x1, x2) m).
    Person arrays are the world-frame force (n, 2) N for a push, or (pos, vel, shake) for
    the patient; the start is where the hand holds the handle (task start A with the
    demonstrations' start spread, drawn last as in :func:`simulate_assisted`). ``frame``:
    :func:`tick_frames` of the table for n_ticks (computed here when not given)."""
    n = n_ticks(table, params)
    t = np.arange(n, dtype=np.float64) * params.dt
    rng = run_rng(seed, index)
    push = draw_push(rng, index, f_max, task.movement_time)
    if push.kind == "patient":
        pos, vel = patient_intention(task, style, rng, t)
        person: Any = (pos, vel, push_tremor(rng, t, style))
    else:
        shake = None if push.kind == "diagonal" else push_tremor(rng, t, style)
        theta, *trig = frame if frame is not None else tick_frames(table, n)
        person = push_force(push, theta, t, shake, f_max, (trig[0], trig[1]))
    noise = sensor_noise(rng, n, params.sensor_noise)
    return push, person, noise, start_position(task, rng)


def tick_frames(table: ControlTable, n: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The schedule's frame angle per tick of a run of n ticks (held after the last) and its
    cos and sin, (n,) each: what every TN-frame push of a check turns with."""
    theta = _per_tick(table.theta, n)
    return theta, np.cos(theta), np.sin(theta)


def hand_inputs(person: Any, push: Push, n: int) -> tuple[FloatArray, ...]:
    """The six per-tick series (x1, x2, v1, v2, w1, w2) of the one hand model every run uses:
    :class:`ImpedanceHand` pulls toward a plan (x, v) with the arm's impedance, plus a force
    w. The patient: its plan and tremor. A push: no plan and no impedance (stiffness and
    damping 0 for that run), w the push force (tremor included, limited to f_max)."""
    if push.kind == "patient":
        pos, vel, shake = person
        return pos[:, 0], pos[:, 1], vel[:, 0], vel[:, 1], shake[:, 0], shake[:, 1]
    zero = np.zeros(n)
    return zero, zero, zero, zero, person[:, 0], person[:, 1]


def _simulate(table: ControlTable, limits: SafetyLimits, tank: TankSettings | None,
              drawn: list, style: PatientStyle, f_max: float,
              params: RobotParameters, side_by_side: bool | None = None) -> BatchPaths:
    """The closed loop of the drawn runs: side by side (:func:`batch_loop`, then the loop),
    or one by one on floats (``side_by_side`` as :func:`rlfd_cli.tickmath.on_arrays` takes
    it: by default floats when the runs are too few for arrays to pay); the same paths."""
    if on_arrays(len(drawn), side_by_side):
        return run_paths_batch(*batch_loop(table, limits, tank, drawn, style, f_max, params))
    n = n_ticks(table, params)
    runs = [(robot_alone(push, person, noise, start, n, style, f_max, params),
             make_controller(table, limits, tank)) for push, person, noise, start in drawn]
    return run_paths_alone(runs, n, _logged(table, tank))


def robot_alone(push: Push, person: Any, noise: Any, start: Any, n: int, style: PatientStyle,
                f_max: float, params: RobotParameters) -> SimulatedRobot:
    """The robot of one drawn run on floats (the float tick), the hand holding it: the run
    exactly as its column of :func:`batch_loop`'s arrays (a push: no plan, no impedance)."""
    plan_x1, plan_x2, plan_v1, plan_v2, w1, w2 = (
        v.tolist() for v in hand_inputs(person, push, n))
    patient = push.kind == "patient"
    hand = ImpedanceHand((plan_x1, plan_x2, plan_v1, plan_v2), (w1, w2),
                         style.arm_stiffness if patient else 0.0,
                         style.arm_damping if patient else 0.0, f_max, ScalarOps)
    return simulated_robot(params, hand, (float(start[0]), float(start[1])), noise)


def batch_loop(table: ControlTable, limits: SafetyLimits, tank: TankSettings | None,
               drawn: list, style: PatientStyle, f_max: float, params: RobotParameters,
               ) -> tuple[Any, Any, int, int, tuple[str, ...]]:
    """The arguments of :func:`run_paths_batch` for the drawn runs: the robot with the hand
    holding it (every per-tick series read as rows of B runs, :class:`RowBlocks`), the
    controller, ticks, batch and the logged state. A push's plan columns are zero (no plan,
    no arm impedance)."""
    batch = len(drawn)
    n = n_ticks(table, params)
    values = [(*hand_inputs(person, push, n), *noise) for push, person, noise, _ in drawn]
    patient = np.array([d[0].kind == "patient" for d in drawn])
    series = [RowBlocks([v[c] if p else None for v, p in zip(values, patient, strict=True)]
                        if c < 4 else [v[c] for v in values], n) for c in range(8)]
    hand = ImpedanceHand((series[0], series[1], series[2], series[3]), (series[4], series[5]),
                         np.where(patient, style.arm_stiffness, 0.0),
                         np.where(patient, style.arm_damping, 0.0), f_max, ArrayOps)
    noise = (series[6], series[7])
    start = (np.array([d[3][0] for d in drawn]), np.array([d[3][1] for d in drawn]))
    robot = simulated_robot(params, hand, start, noise)
    controller = make_controller(table, limits, tank, ops=ArrayOps, batch=batch)
    return robot, controller, n, batch, _logged(table, tank)


def _logged(table: ControlTable, tank: TankSettings | None) -> tuple[str, ...]:
    """What a check logs per tick besides the position: e1, e2 (m) and the controller's
    stiffness and index state (not the tank level)."""
    return ("e1", "e2", *(x for x in logged_state(table, tank) if x != "tank"))


class RowBlocks:
    """Row i (B,) of an (n, B) per-tick series whose column b is ``columns[b]`` (n,) (None:
    zeros), without the (n, B) array: rows are copied into a (ROW_BLOCK, B) buffer a block
    of ticks at a time, when a tick first reads that block. The values are the columns'
    own. Laying out 8 series of 500 runs as (n, B) touched ~0.5 GB a worker (page faults
    and a strided copy: ~0.5 s); a block is the runs' slices stacked as rows (contiguous
    copies) and turned once into the buffer, which is reused. A row is valid until a row of
    another block is read: the tick reads a row once, at once, in tick order (any order is
    correct, only slower)."""

    def __init__(self, columns: list[FloatArray | None], n: int, block: int = ROW_BLOCK) -> None:
        self._index = np.array([b for b, c in enumerate(columns) if c is not None], np.intp)
        self._columns = [c for c in columns if c is not None]
        self._all = len(self._columns) == len(columns)
        self._n = n
        self._block = block
        self._buffer = np.zeros((min(block, n), len(columns)))
        self._start = -1

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, i: int) -> FloatArray:
        if not 0 <= i < self._n:
            raise IndexError(f"row {i} of {self._n}")
        start = i - i % self._block
        if start != self._start:
            self._fill(start)
        return self._buffer[i - start]

    def _fill(self, start: int) -> None:
        end = min(start + self._block, self._n)
        rows = self._buffer[:end - start]
        if self._columns:  # the runs' slices as rows, then turned: one strided pass
            runs = np.array([c[start:end] for c in self._columns])
            if self._all:
                rows[...] = runs.T
            else:  # the other columns stay zero
                rows[:, self._index] = runs.T
        self._start = start


def first_passages(x1: FloatArray, x2: FloatArray, gap: Any, start: int = 0) -> FloatArray:
    """First passage (step index + fraction, inf if none) through the gap's opening of B
    paths (n, B) m whose first sample is step ``start`` of their runs. Side of the wall
    line: n > 0 or not (exact zeros, which simulated paths do not hit, count as the negative
    side; :func:`rlfd_cli.geometry.evaluate_path` has the exact convention). The sum is
    rounded as it is stored: (step - b + fraction) + b, b the step's BLOCK boundary."""
    u = wall_direction(gap)
    r1, r2 = x1 - gap.centre[0], x2 - gap.centre[1]
    s = r1 * u[0] + r2 * u[1]
    nn = r2 * u[0] - r1 * u[1]
    side = nn > 0
    change = side[1:] != side[:-1]
    n0, n1 = nn[:-1], nn[1:]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(change, n0 / np.where(change, n0 - n1, 1.0), 0.0)
    s_cross = s[:-1] + frac * (s[1:] - s[:-1])
    through = change & (np.abs(s_cross) < gap.width / 2)
    any_through = through.any(axis=0)
    first = np.argmax(through, axis=0)
    step = first + start
    base = step - step % BLOCK
    cols = np.arange(x1.shape[1])
    return np.where(any_through, (step - base + frac[first, cols]) + base, np.inf)


def _block_boxes(x: FloatArray, size: int) -> tuple[FloatArray, FloatArray]:
    """Per block of ``size`` samples and run, the smallest and largest of the block's
    samples and the next block's first (the last block: to the end) of ``x`` (n, B):
    (ceil(n / size), B) each, NaN where a NaN sample is."""
    n, batch = x.shape
    whole = n // size
    body = x[:whole * size].reshape(whole, size, batch)
    lo, hi = body.min(axis=1), body.max(axis=1)
    if n > whole * size:  # the partial last block
        tail = x[whole * size:]
        lo = np.vstack([lo, tail.min(axis=0, keepdims=True)])
        hi = np.vstack([hi, tail.max(axis=0, keepdims=True)])
    first = x[size::size]  # each block's last sample is the next block's first
    lo[:first.shape[0]] = np.minimum(lo[:first.shape[0]], first)
    hi[:first.shape[0]] = np.maximum(hi[:first.shape[0]], first)
    return lo, hi


def _walls(x1: FloatArray, x2: FloatArray, gaps: list, reach: float, clearance: FloatArray,
           passage: FloatArray) -> None:
    """Each gap's smallest clearance and first passage (B, G) of paths (n, B) m, written
    into ``clearance`` and ``passage`` (filled with inf): per time block of WALL_BLOCK steps
    (its last sample the next block's first), :func:`min_clearance_batch` and
    :func:`first_passages` on the runs that block could change. The results are those of
    every block on every run. A block's samples, and so its steps (segments between them),
    lie in their bounding box; in the gap's frame (s along the wall, n across it) that box
    lies in [s_lo, s_hi] x [n_lo, n_hi] (the rotated corners' range), whose distance to the
    solid pieces (|s| in [width/2, wall_length/2] on n = 0) is hypot(dn, ds), dn the
    n-range's distance to 0 and ds the s-range's to the pieces. So the block cannot come
    nearer than that to a piece: it cannot lower a clearance already below it - reach, and
    a block whose n-range stays on one side of the line holds no passage (a change of
    side). Both tests keep BOUND_MARGIN (far above the rounding of either computation) on
    the safe side. Blocks are taken nearest first for the clearance (a minimum is
    order-free), in time order for the first passage. A NaN sample makes its block count as
    near."""
    n = x1.shape[0]
    starts = range(0, n, WALL_BLOCK)
    (lo1, hi1), (lo2, hi2) = _block_boxes(x1, WALL_BLOCK), _block_boxes(x2, WALL_BLOCK)
    spans = [(int(a), min(int(a) + WALL_BLOCK + 1, n)) for a in starts]
    usable = [k for k, (a, end) in enumerate(spans) if end - a >= 2]
    for j, gap in enumerate(gaps):
        u = wall_direction(gap)
        c1, c2 = gap.centre
        a1, b1, a2, b2 = lo1 - c1, hi1 - c1, lo2 - c2, hi2 - c2
        s_lo = np.minimum(u[0] * a1, u[0] * b1) + np.minimum(u[1] * a2, u[1] * b2)
        s_hi = np.maximum(u[0] * a1, u[0] * b1) + np.maximum(u[1] * a2, u[1] * b2)
        n_lo = np.minimum(u[0] * a2, u[0] * b2) + np.minimum(-u[1] * a1, -u[1] * b1)
        n_hi = np.maximum(u[0] * a2, u[0] * b2) + np.maximum(-u[1] * a1, -u[1] * b1)
        half_w, half_l = gap.width / 2, gap.wall_length / 2
        ds = np.minimum(np.maximum(np.maximum(half_w - s_hi, s_lo - half_l), 0.0),
                        np.maximum(np.maximum(-half_l - s_hi, s_lo + half_w), 0.0))
        dn = np.maximum(np.maximum(n_lo, -n_hi), 0.0)
        bound = np.hypot(dn, ds) - reach - BOUND_MARGIN  # (S, B) m
        for k in sorted(usable, key=lambda k: np.fmin.reduce(bound[k])):  # nearest first
            cols = np.flatnonzero(~(bound[k] >= clearance[:, j]))
            if cols.size:
                a, end = spans[k]
                part = min_clearance_batch(x1[a:end, cols], x2[a:end, cols], gap, reach)
                clearance[cols, j] = np.minimum(clearance[cols, j], part)
        one_side = (n_lo > BOUND_MARGIN) | (n_hi < -BOUND_MARGIN)  # no change of side
        for k in usable:
            cols = np.flatnonzero(~np.isfinite(passage[:, j]) & ~one_side[k])
            if cols.size:
                a, end = spans[k]
                passage[cols, j] = first_passages(x1[a:end, cols], x2[a:end, cols], gap, a)


def score(paths: BatchPaths, table: ControlTable, sigma: tuple[FloatArray, FloatArray],
          task: Any, k_max: float, tank: bool) -> dict[str, Any]:
    """Per-run numbers of a batch (see :class:`ChunkResult`); ``sigma`` the schedule's
    (sigma_t, sigma_n) (n,) m, ``k_max`` N/m the cap, ``tank`` whether the applied stiffness
    was logged per run (the energy tank). On the progress reference the table index each
    run read per tick (state ``j``) gives its target, frame, sigma and stiffness. Computed
    in time blocks (memory and cache)."""
    x1, x2 = paths.x1, paths.x2
    n, batch = x1.shape
    gaps = list(task.gaps)
    clock = np.minimum(np.arange(n), table.t.shape[0] - 1)
    # The table index each run read per tick: (n, B) on the progress reference, else (n, 1).
    read = paths.state["j"].astype(np.intp) if "j" in paths.state else clock[:, None]
    clock_mu = table.mu[clock]
    sig_t_all, sig_n_all = sigma
    clearance = np.full((batch, len(gaps)), np.inf)
    passage = np.full((batch, len(gaps)), np.inf)
    dev = np.zeros(batch)
    free = np.zeros(batch)
    sum_k = np.zeros(batch)
    sum_d2 = np.zeros(batch)
    limit = k_max * (1 - 1e-9)
    _walls(x1, x2, gaps, task.reach, clearance, passage)
    cos_table, sin_table = np.cos(table.theta), np.sin(table.theta)
    for a in range(0, n, BLOCK):
        b = min(a + BLOCK, n)
        k_parts, d2_parts = [], []
        for lo in range(a, b, PIECE):  # maxima per cache-sized piece; sums per block
            hi = min(lo + PIECE, b)
            r = read[lo:hi]
            c, s = cos_table[r], sin_table[r]  # = cos, sin of theta[r], without 2 n B cos/sin
            d1, d2 = x1[lo:hi] - table.mu[r, 0], x2[lo:hi] - table.mu[r, 1]
            rt = np.abs(c * d1 + s * d2) / sig_t_all[r]
            rn = np.abs(c * d2 - s * d1) / sig_n_all[r]
            kt = paths.state["k_t"][lo:hi] if tank else table.k_t[r]
            kn = paths.state["k_n"][lo:hi] if tank else table.k_n[r]
            dev = np.maximum(dev, np.maximum(rt.max(axis=0), rn.max(axis=0)))
            free = np.maximum(free, np.where(kt < limit, rt, 0.0).max(axis=0))
            free = np.maximum(free, np.where(kn < limit, rn, 0.0).max(axis=0))
            k_parts.append(kt + kn)
            c1, c2 = x1[lo:hi] - clock_mu[lo:hi, :1], x2[lo:hi] - clock_mu[lo:hi, 1:]
            d2_parts.append(c1 * c1 + c2 * c2)
        # The sums run over the whole block in tick order, as they always have.
        sum_k += np.broadcast_to(np.concatenate(k_parts), (b - a, batch)).sum(axis=0)
        sum_d2 += np.concatenate(d2_parts).sum(axis=0)
    goal = task.goal.position
    final = np.hypot(x1[-1] - goal[0], x2[-1] - goal[1])
    audit = energy_audit((paths.state["e1"], paths.state["e2"]), table.theta,
                         paths.state["k_t"] if tank else table.k_t,
                         paths.state["k_n"] if tank else table.k_n, table.tau, table.dt,
                         k_tn=paths.state.get("k_tn") if tank else None, index=read)
    path = np.stack([x1[::PATH_EVERY], x2[::PATH_EVERY]], axis=-1).astype(np.float32)
    # Every 100 ms (the kept paths' every 10th sample) is plenty for an RMS over seconds.
    coarse = path[::10].astype(float)
    near = path_distance(coarse[..., 0], coarse[..., 1], table.mu)
    return {"clearance": clearance, "passage": passage, "final_distance": final,
            "dev_sigma": dev, "dev_sigma_free": free,
            "audit": {"injected_j": audit.injected, "released_j": audit.released,
                      "dissipated_j": audit.dissipated, "rotation_j": audit.rotation,
                      "net_generated_j": audit.net_generated,
                      "max_net_generated_j": audit.max_net_generated},
            "paths": path, "mean_k": sum_k / (2 * n), "rms_dev": np.sqrt(sum_d2 / n),
            "rms_path_dev": np.sqrt(np.nanmean(near * near, axis=0))}


def simulate_chunk(table: ControlTable, limits: SafetyLimits, task: Any, f_max: float,
                   seed: int, indices: list[int], sigma: tuple[FloatArray, FloatArray],
                   tank: TankSettings | None = None,
                   style: PatientStyle | None = None,
                   params: RobotParameters | None = None,
                   side_by_side: bool | None = None) -> ChunkResult:
    """Simulate and score runs ``indices`` of seed ``seed`` side by side in one batch
    (patients and pushes together, one hand model; ``side_by_side`` False, or None with
    few runs: one by one on floats, the same results); results in the order of ``indices``.
    ``sigma``: the schedule's (sigma_t, sigma_n) (n,) m, for deviations in sigma units."""
    style = style or PatientStyle()
    params = params or RobotParameters()
    with small_pages():
        frame = tick_frames(table, n_ticks(table, params))
        drawn = [scenario_inputs(table, task, f_max, seed, k, style, params, frame)
                 for k in indices]
        paths = _simulate(table, limits, tank, drawn, style, f_max, params, side_by_side)
        pushes = [d[0] for d in drawn]
        del drawn
        scored = score(paths, table, sigma, task, limits.k_max,
                       tank is not None and tank.enabled)
    return ChunkResult(list(indices), pushes,
                       scored["clearance"], scored["passage"], scored["final_distance"],
                       scored["dev_sigma"], scored["dev_sigma_free"], scored["audit"],
                       paths.reasons, scored["paths"], scored["mean_k"], scored["rms_dev"],
                       scored["rms_path_dev"])

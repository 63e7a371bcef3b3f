"""Group ``batch``: 100 assisted trials side by side (numpy arrays of shape (100,) through the
same tick code) against the same 100 trials one by one; real-time factor in aggregate.

When the side-by-side target is missed, the group also explains where the time goes: a
cProfile of one batch run, a closed-loop replica of ``run_assisted_batch`` with a timer
around each part of the tick, and the unit costs of the numpy calls the tick is made of.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable

import numpy as np

import common
from common import Context, Row

NAME = "batch"
DESCRIPTION = "simulate_assisted, 100 trials side by side vs one by one (profile on MISS)"

N_TRIALS = 100
TARGET_RT = 1000.0


def run(ctx: Context) -> list[Row]:
    common.table()
    n_trials = ctx.repeats(N_TRIALS, 10)  # quick: a smoke run on 10 trials
    indices = list(range(n_trials))
    last: dict[bool, list] = {}  # only the latest logs are kept (~90 MB per 100 runs)

    def runs(side_by_side: bool) -> None:
        last.pop(side_by_side, None)
        last[side_by_side] = common.assisted(indices, side_by_side)

    runs(True)  # warm-up: the first 100-run call also grows the heap (~200 MB)
    batch = common.time_calls(lambda: runs(True), ctx.repeats(5, 1), warmup=0)
    seq = common.time_calls(lambda: runs(False), ctx.repeats(3, 1), warmup=0)
    batch_logs, seq_logs = last[True], last[False]
    sim_s = common.simulated_seconds(batch_logs)
    b_med, s_med = common.median(batch), common.median(seq)
    rt, rt_best = sim_s / b_med, sim_s / min(batch)
    n_ticks = max(log.t.shape[0] for log in batch_logs)
    diff = max(float(np.abs(a.position - b.position).max()) if a.t.shape == b.t.shape
               else float("inf") for a, b in zip(batch_logs, seq_logs, strict=True))
    stops = sorted({log.stop_reason for log in batch_logs})
    status = common.verdict(rt, TARGET_RT, higher_is_better=True)
    rows = [
        Row(
            name="batch.side_by_side_100",
            measured=f"{rt:.0f}x real time; {common.fmt_median_min(batch)}",
            target=f">= {TARGET_RT:g}x real time (<= {sim_s / TARGET_RT:.2f} s)",
            status=status,
            notes=common.join_notes(
                f"{n_trials} x {sim_s / n_trials:.2f} s simulated = {sim_s:.0f} s; "
                f"{rt_best:.0f}x at the min",
                f"{b_med / n_ticks * 1e6:.0f} us per batch tick ({n_ticks} ticks), "
                f"{b_med / n_ticks / n_trials * 1e6:.2f} us per trial-tick",
                f"stops: {', '.join(stops)}",
                "median misses but min passes: load-sensitive"
                if status == "MISS" and rt_best >= TARGET_RT else ""),
            value=rt, unit="x real time", samples=batch,
            extra={"simulated_s": sim_s, "realtime_factor_min_time": rt_best,
                   "batch_ticks": n_ticks},
        ),
        Row(
            name="batch.one_by_one_100",
            measured=f"{sim_s / s_med:.0f}x real time; {common.fmt_median_min(seq)}",
            target="comparison",
            status="INFO",
            notes=common.join_notes(
                f"same 100 trials, scalar path: side by side is {s_med / b_med:.1f}x faster "
                "(same run)",
                f"max |position diff| vs side by side {diff:.1e} m"),
            value=sim_s / s_med, unit="x real time", samples=seq,
            extra={"speedup_side_by_side": s_med / b_med, "max_position_diff_m": diff},
        ),
    ]
    rows.append(_crossover(ctx))
    if ctx.explain(status):
        ctx.detail("batch.side_by_side_100 profile (cProfile of one run, by tottime)",
                   common.profile_call(lambda: common.assisted(indices, True), top=25))
        ctx.detail("batch.side_by_side_100 phases (public-API replica of simulate_assisted)",
                   _phases(n_trials, b_med, batch_logs, ctx.repeats(3, 1)))
        ctx.detail("numpy unit costs on (100,) float arrays vs Python floats", _unit_costs())
    return rows


def _crossover(ctx: Context) -> Row:
    """B runs side by side against the same B one by one, for a few B, in CPU seconds
    (process time: the machine is shared): a line through each (floats a B, arrays c + d B)
    gives where arrays start to pay, against the number rlfd uses."""
    from rlfd_cli.tickmath import ARRAY_PATH_FROM_RUNS

    sizes = (2, 6, 10, 14) if ctx.quick else (2, 4, 6, 8, 10, 12, 14, 16)

    def cpu(indices: list[int], side_by_side: bool) -> float:
        start = time.process_time()
        common.assisted(indices, side_by_side)
        return time.process_time() - start

    arrays, floats = [], []
    for b in sizes:  # alternately, so that both see the same load
        indices = list(range(b))
        arrays.append(min(cpu(indices, True) for _ in range(2)))
        floats.append(min(cpu(indices, False) for _ in range(2)))
    x = np.array(sizes, dtype=float)
    per_run = float(np.dot(x, floats) / np.dot(x, x))  # floats: a B
    d, c = (float(v) for v in np.polyfit(x, arrays, 1))  # arrays: c + d B
    pays_from = c / (per_run - d) if per_run > d else float("inf")
    return Row(
        name="batch.arrays_pay_from",
        measured=f"{pays_from:.1f} runs",
        target=f"context: rlfd goes side by side from {ARRAY_PATH_FROM_RUNS} runs",
        status="INFO",
        notes=common.join_notes(
            f"CPU s, min of 2: floats {per_run:.3f} s a run; arrays {c:.2f} s + {d:.3f} s "
            "a run",
            "B: floats / arrays " + ", ".join(f"{b}: {f:.2f}/{a:.2f}" for b, f, a in
                                              zip(sizes, floats, arrays, strict=True))),
        value=pays_from, unit="runs",
        extra={"sizes": list(sizes), "floats_cpu_s": floats, "arrays_cpu_s": arrays,
               "array_path_from_runs": ARRAY_PATH_FROM_RUNS},
    )


def _replica(batch: int):
    """What simulate_assisted builds before calling run_assisted_batch for ``batch`` patient
    runs (same calls, same order of random draws), from public APIs: robot, controller, n."""
    from rlfd_cli.control.tnvic import TNVIC
    from rlfd_cli.sim.people import ImpedanceHand, patient_intention, tremor
    from rlfd_cli.sim.robot import sensor_noise, simulated_robot
    from rlfd_cli.sim.scenarios import HOLD_TIME, PATIENT, ROBOT, run_rng
    from rlfd_cli.tickmath import ArrayOps

    table = common.table()
    f_max = common.fitted().schedule.f_max
    n = table.t.shape[0] + round(HOLD_TIME / ROBOT.dt)
    t = np.arange(n) * ROBOT.dt
    rngs = [run_rng(common.ASSIST_SEED, i) for i in range(batch)]
    people = []
    for rng in rngs:
        pos, vel = patient_intention(common.task(), PATIENT, rng, t)
        people.append((pos, vel, tremor(rng, t, PATIENT.tremor_amplitude, PATIENT.tremor_hz)))
    noises = [sensor_noise(rng, n, ROBOT.sensor_noise) for rng in rngs]
    noise = tuple(np.stack([np.asarray(nz[a]) for nz in noises], axis=1) for a in (0, 1))
    pos_a, vel_a, shake_a = (np.stack([p[j] for p in people], axis=1) for j in (0, 1, 2))
    hand = ImpedanceHand((pos_a[..., 0], pos_a[..., 1], vel_a[..., 0], vel_a[..., 1]),
                         (shake_a[..., 0], shake_a[..., 1]), PATIENT.arm_stiffness,
                         PATIENT.arm_damping, f_max, ArrayOps)
    start = (np.full(batch, float(table.mu[0, 0])), np.full(batch, float(table.mu[0, 1])))
    robot = simulated_robot(ROBOT, hand, start, noise)
    controller = TNVIC(table, common.limits(), ops=ArrayOps, batch=batch)
    return robot, controller, n


def _instrumented_loop(batch: int) -> tuple[np.ndarray, list[str], float, int]:
    """The loop of run_assisted_batch on a fresh replica with a clock around each part:
    ns per part summed over the run, part names, person.force's own ns per tick, ticks."""
    robot, controller, n = _replica(batch)
    hand = robot.person
    clock = time.perf_counter_ns
    names = ["robot.read", "TNVIC.step", "stop check (&, ~, .any)", "robot.command",
             "robot.tick (incl. person.force)", "log rows (8 x (B,) writes)",
             "timer pair (empty)"]
    total = np.zeros(len(names))
    logs = {k: np.empty((n, batch)) for k in ("x1", "x2", "c1", "c2", "f1", "f2", "e1", "e2")}
    active = np.ones(batch, dtype=bool)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        for i in range(n):
            t0 = clock()
            x1, x2, f1, f2 = robot.read()
            t1 = clock()
            d1, d2, force_ok, command_ok = controller.step(x1, x2, f1, f2)
            t2 = clock()
            failed = active & ~(force_ok & command_ok)
            failed.any()
            t3 = clock()
            robot.command(d1, d2)
            t4 = clock()
            robot.tick()
            t5 = clock()
            for key, value in (("x1", x1), ("x2", x2), ("c1", d1), ("c2", d2), ("f1", f1),
                               ("f2", f2), ("e1", controller.e1), ("e2", controller.e2)):
                logs[key][i] = value
            t6 = clock()
            t7 = clock()
            total += (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5, t7 - t6)
        start = clock()  # person.force alone (it runs inside robot.tick), on the final state
        for i in range(n):
            hand.force(i, robot.x1, robot.x2, robot.v1, robot.v2)
        hand_ns = (clock() - start) / n
    return total, names, hand_ns, n


def _extraction(batch: int, n: int) -> tuple[float, float]:
    """s to cut (n, B) logs into B runs of (n, 2) columns as run_assisted_batch does (column
    slices v[:n, b], stacked), and the same after one contiguous transpose per log."""
    rng = np.random.default_rng(0)
    logs = [rng.normal(size=(n, batch)) for _ in range(8)]
    pairs = [(logs[2 * j], logs[2 * j + 1]) for j in range(4)]

    def strided() -> None:
        for b in range(batch):
            for u, v in pairs:
                np.stack([np.asarray(u[:n, b]), np.asarray(v[:n, b])], axis=-1)

    def transposed() -> None:
        flipped = [(np.ascontiguousarray(u.T), np.ascontiguousarray(v.T)) for u, v in pairs]
        for b in range(batch):
            for u, v in flipped:
                np.stack([u[b, :n], v[b, :n]], axis=-1)

    return (min(common.time_calls(strided, 3, warmup=0)),
            min(common.time_calls(transposed, 3, warmup=0)))


def _noise_setup(batch: int, n: int) -> tuple[float, float]:
    """s for the batch's sensor noise as simulate_assisted makes it (per-run lists, then
    converted back and stacked), and for the same random draws kept as arrays."""
    from rlfd_cli.sim.robot import sensor_noise
    from rlfd_cli.sim.scenarios import ROBOT, run_rng

    std = ROBOT.sensor_noise

    def via_lists() -> None:
        noises = [sensor_noise(run_rng(0, i), n, std) for i in range(batch)]
        tuple(np.stack([np.asarray(nz[a]) for nz in noises], axis=1) for a in (0, 1))

    def as_arrays() -> None:
        draws = [(g.normal(0.0, std, n), g.normal(0.0, std, n))
                 for g in (run_rng(0, i) for i in range(batch))]
        tuple(np.stack([d[a] for d in draws], axis=1) for a in (0, 1))

    return (min(common.time_calls(via_lists, 3, warmup=0)),
            min(common.time_calls(as_arrays, 3, warmup=0)))


def _phases(batch: int, measured_s: float, reference: list, repeats: int) -> str:
    """Where one side-by-side run's wall time goes, phase by phase, then inside the tick."""
    from rlfd_cli.sim.closed_loop import run_assisted_batch

    whole, setup, rab, check = [], [], [], []
    for _ in range(repeats):  # interleaved, so that the phases share the machine's conditions
        gc.collect()
        start = time.perf_counter()
        common.assisted(list(range(batch)), True)
        whole.append(time.perf_counter() - start)
        gc.collect()
        start = time.perf_counter()
        robot, controller, n = _replica(batch)
        setup.append(time.perf_counter() - start)
        start = time.perf_counter()
        logs = run_assisted_batch(robot, controller, n, batch)
        rab.append(time.perf_counter() - start)
        check.append(max(float(np.abs(a.position - b.position).max())
                         for a, b in zip(logs, reference, strict=True)))
        del logs, robot, controller
    total, names, hand_ns, n = _instrumented_loop(batch)
    loop_s = total[:-1].sum() * 1e-9
    strided, transposed = _extraction(batch, n)
    as_lists, as_arrays = _noise_setup(batch, n)
    per_tick = total / n / 1e3
    lines = [
        f"simulate_assisted, {batch} side by side (min of {repeats}, interleaved with the "
        "replica) "
        f"{min(whole):7.3f} s  [median in the row: {measured_s:.3f} s]",
        f"  setup: plans, tremor, noise as lists -> stacked, objects (min) {min(setup):7.3f} s",
        f"    of which sensor noise: drawn, .tolist() per run, np.asarray + np.stack back "
        f"{as_lists:7.3f} s; the same draws kept as arrays {as_arrays:7.3f} s",
        f"  run_assisted_batch on that setup (min) {min(rab):7.3f} s  (replica matches "
        f"simulate_assisted to {max(check):.1e} m)",
        f"    tick loop, {n} ticks (instrumented) {loop_s:7.3f} s",
        f"    per-run logs by column slices v[:n, b] (replayed alone) {strided:7.3f} s; after "
        f"one transpose per log {transposed:7.3f} s",
        "",
        f"inside one batch tick (B={batch}), us:",
    ]
    lines += [f"  {name:34s} {us:7.1f}" for name, us in zip(names, per_tick, strict=True)]
    lines.append(f"  {'sum (without timer pair)':34s} {per_tick[:-1].sum():7.1f}")
    lines.append(f"  {'person.force alone':34s} {hand_ns / 1e3:7.1f}  (part of robot.tick)")
    return "\n".join(lines)


def _unit_costs() -> str:
    """ns per call of the operations the tick is written with, for (100,) arrays and floats."""
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=100), rng.normal(size=100)
    positive = np.abs(a)
    rows2d = rng.normal(size=(1000, 100))
    x, y = 0.3, 1.7
    cases: list[tuple[str, Callable[[], object]]] = [
        ("empty lambda (subtract)", lambda: None),
        ("array a * b", lambda: a * b),
        ("array a + b * 0.5", lambda: a + b * 0.5),
        ("np.sqrt(|a|)", lambda: np.sqrt(positive)),
        ("np.tanh(a)", lambda: np.tanh(a)),
        ("np.maximum(a, 0.1)", lambda: np.maximum(a, 0.1)),
        ("np.clip(a, -1, 1)", lambda: np.clip(a, -1.0, 1.0)),
        ("a <= b (bool array)", lambda: a <= b),
        ("bool_array.any()", lambda: (a > 10).any()),
        ("rows2d[7] (row view)", lambda: rows2d[7]),
        ("rows2d[7] = a (row write)", lambda: rows2d.__setitem__(7, a)),
        ("float x * y", lambda: x * y),
        ("float x + y * 0.5", lambda: x + y * 0.5),
    ]
    lines = []
    for label, fn in cases:
        best = float("inf")
        for _ in range(5):
            start = time.perf_counter_ns()
            for _ in range(20_000):
                fn()
            best = min(best, (time.perf_counter_ns() - start) / 20_000)
        lines.append(f"{label:30s} {best:7.0f} ns per call (incl. the lambda)")
    return "\n".join(lines)

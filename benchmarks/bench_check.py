"""Group ``check``: ``rlfd check``'s Monte Carlo, 1000 runs of the ~12 s sample task (the
fitted schedule plus the 1 s hold), side by side as arrays on both cores, against the same
runs one by one on the float path (a sample of them, extrapolated per run).

Run alone: ``python benchmarks/bench_check.py`` prints the table; ``benchmarks/run.py -g
check`` includes it in the suite. The target (issue 18): 1000 runs <= 5 s on two workers
(issue 9's was 15 s). A breakdown row splits one worker's share (its chunk) into the runs'
draws, the batch's set-up (robot, hand, controller; the ticks read the series in blocks,
so copying them is part of the tick loop), the 1 kHz tick loop and the scoring (with its
wall clearances and energy audit named), in CPU seconds.
"""

from __future__ import annotations

import gc
import os
import resource
import sys
import time

import numpy as np

import common
from common import Context, Row

NAME = "check"
DESCRIPTION = "rlfd check Monte Carlo: 1000 runs side by side on 2 cores vs one by one"

N_RUNS = 1000
N_ONE_BY_ONE = 12
TARGET_S = 5.0
SEED = 0


def _setup():
    from rlfd_cli.workflow.checking import CheckOptions, make_setup

    return make_setup(common.fitted().schedule, common.task(), CheckOptions(runs=N_RUNS))


def _breakdown(setup, runs: int) -> dict[str, float]:
    """CPU seconds of one chunk of ``runs`` runs (a worker's share of the check), by stage,
    on ordinary pages as in a worker: the draws, the batch's set-up (its series are copied
    in blocks by the tick loop), the 1 kHz tick loop, the scoring; and, timed again on the
    same paths, the scoring's wall clearances and passages and its energy audit (the rest
    of the scoring: deviations, path distance, kept paths)."""
    from rlfd_cli.control.energy import energy_audit
    from rlfd_cli.robot.loop import run_paths_batch
    from rlfd_cli.sim import montecarlo as mc
    from rlfd_cli.sim.people import PatientStyle
    from rlfd_cli.sim.robot import RobotParameters

    s, style, params = setup.schedule, PatientStyle(), RobotParameters()
    table = setup.table
    tank = setup.tank is not None and setup.tank.enabled
    out = {}
    with mc.small_pages():
        c = time.process_time()
        frame = mc.tick_frames(table, mc.n_ticks(table, params))
        drawn = [mc.scenario_inputs(table, setup.task, s.f_max, SEED, k, style, params, frame)
                 for k in range(runs)]
        out["draws"] = time.process_time() - c
        c = time.process_time()
        loop = mc.batch_loop(table, setup.limits, setup.tank, drawn, style, s.f_max, params)
        out["series"] = time.process_time() - c
        del drawn
        c = time.process_time()
        paths = run_paths_batch(*loop)
        out["ticks"] = time.process_time() - c
        del loop
        c = time.process_time()
        mc.score(paths, table, (s.sigma_t, s.sigma_n), setup.task, setup.limits.k_max, tank)
        out["scoring"] = time.process_time() - c
        gaps = list(setup.task.gaps)
        c = time.process_time()
        inf = np.full((runs, len(gaps)), np.inf)
        mc._walls(paths.x1, paths.x2, gaps, setup.task.reach, inf.copy(), inf.copy())
        walls = time.process_time() - c
        read = paths.state["j"].astype(np.intp) if "j" in paths.state else \
            np.minimum(np.arange(paths.x1.shape[0]), table.t.shape[0] - 1)[:, None]
        c = time.process_time()
        energy_audit((paths.state["e1"], paths.state["e2"]), table.theta,
                     paths.state["k_t"] if tank else table.k_t,
                     paths.state["k_n"] if tank else table.k_n, table.tau, table.dt,
                     k_tn=paths.state.get("k_tn") if tank else None, index=read)
        audit = time.process_time() - c
    return out | {"of which walls": walls, "of which audit": audit}


def run(ctx: Context) -> list[Row]:
    from rlfd_cli.workflow.check_replay import replay_one
    from rlfd_cli.workflow.checking import run_monte_carlo

    setup = _setup()
    runs = ctx.repeats(N_RUNS, 20)
    ticks = setup.table.t.shape[0] + 1000
    sim_s = runs * ticks * setup.table.dt

    def batch(workers: int) -> None:
        run_monte_carlo(setup, SEED, runs, workers)

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    two = common.time_calls(lambda: batch(2), ctx.repeats(3, 1), warmup=0)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime) / len(two)
    one = common.time_calls(lambda: batch(1), ctx.repeats(1, 1), warmup=0)
    gc.collect()
    start = time.perf_counter()
    for k in range(N_ONE_BY_ONE):
        replay_one(setup, SEED, 4 + k)  # runs 4.. (0-3 are the diagonals), the float path
    per_run = (time.perf_counter() - start) / N_ONE_BY_ONE
    seq_s = per_run * runs
    t2, t1 = common.median(two), common.median(one)
    share = -(-runs // 2)
    parts = _breakdown(setup, share)
    total = sum(v for k, v in parts.items() if not k.startswith("of which"))
    load = common.load_average()
    status = common.verdict(t2 * N_RUNS / runs, TARGET_S)
    return [
        Row(name=f"check.side_by_side_{runs}_2_workers", measured=common.fmt_median_min(two),
            target=f"<= {TARGET_S:g} s for {N_RUNS} runs" if runs == N_RUNS else
            f"<= {TARGET_S * runs / N_RUNS:g} s ({runs} of {N_RUNS} runs, quick)",
            status=status,
            notes=common.join_notes(
                f"{runs} runs x {ticks * setup.table.dt:.2f} s = {sim_s:.0f} s simulated: "
                f"{sim_s / t2:.0f}x real time",
                f"CPU {cpu:.1f} s per call in the workers"
                + (" (wall > 1.2 x CPU / 2: the cores were busy with other work)"
                   if t2 > 0.6 * cpu else ""),
                f"load average {load[0]:.1f} on {os.cpu_count()} cpus (shared machine)",
                common.min_disagrees(two, TARGET_S * runs / N_RUNS)),
            value=t2, unit="s", samples=two,
            extra={"runs": runs, "simulated_s": sim_s, "worker_cpu_s": cpu}),
        Row(name=f"check.side_by_side_{runs}_1_worker", measured=common.fmt_median_min(one),
            target="comparison", status="INFO",
            notes=f"one process: 2 workers are {t1 / t2:.2f}x faster", value=t1, unit="s",
            samples=one),
        Row(name=f"check.one_by_one_{runs}", measured=common.fmt_time(seq_s),
            target="comparison", status="INFO",
            notes=f"{N_ONE_BY_ONE} runs on the float path, {per_run:.3f} s per run, "
            f"extrapolated to {runs}: side by side on 2 cores is {seq_s / t2:.0f}x faster",
            value=seq_s, unit="s", extra={"per_run_s": per_run}),
        Row(name=f"check.one_worker_share_{share}", measured=f"{total:.2f} s CPU",
            target="breakdown", status="INFO",
            notes=", ".join(f"{k} {v:.2f} s" for k, v in parts.items())
            + f" (one process, {share} runs: what each of 2 workers does)",
            value=total, unit="s", extra=parts),
    ]


def main() -> int:
    rows = run(Context(quick="--quick" in sys.argv))

    print(common.format_table(rows))
    return 0 if all(r.status != "MISS" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())

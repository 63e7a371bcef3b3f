"""Group ``report``: ``rlfd report`` on one session (PDF + JSON) and on a batch of 50 sessions
(both cores), through the CLI as a clinical engineer runs it; and the peak memory of one
report against the number of runs in the session (the figures keep each run's thinned
drawn series only, so memory must not grow with the runs' samples).

Timings are wall time of the whole CLI process (imports included); the CPU time of the
single report is printed beside it, since on a shared, loaded machine wall time also
counts the time the process waited for a core."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import common
from common import Context, Row

NAME = "report"
DESCRIPTION = ("rlfd report: one session (<= 1.5 s), a folder of 50 sessions (<= 40 s), "
               "peak memory against runs")

SINGLE_TARGET_S = 1.5
BATCH_TARGET_S = 40.0
BATCH_SIZE = 50
#: Runs in the sessions whose report's peak memory is measured (quick mode: the first two);
#: the growth per run between the last two must stay small (MEMORY_PER_RUN_TARGET_MB): a
#: report keeps the drawn series of at most 40 runs per condition and one page at a time,
#: so what still grows is each run's row (its JSON and table entry) and what HDF5 reads
#: of a file of more objects. Making the 1000-run session takes about 8 min of CPU.
MEMORY_RUNS = (10, 100, 1000)
MEMORY_PER_RUN_TARGET_MB = 0.05


def _rusage_run(argv: list[str]) -> tuple[float, float, float]:
    """(wall s, CPU s, peak RSS MB) of one process."""
    start = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env={**os.environ, "MPLBACKEND": "Agg"})
    _, status, usage = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"failed: {' '.join(argv)}")
    return (time.perf_counter() - start, usage.ru_utime + usage.ru_stime,
            usage.ru_maxrss / 1024)


def _session(folder: Path) -> Path:
    """A session like the demo's: 5 demonstrations, 3 alone, fit, 3 assisted, worst case."""
    session = folder / "session.h5"
    task = str(common.ROOT / "sample_data" / "task_two_gaps.yaml")
    profile = str(common.ROOT / "profiles" / "paper.yaml")
    for args in (["record", str(session), "--profile", profile, "--task", task, "--trials", "5"],
                 ["record", str(session), "--task", task, "--unassisted", "--trials", "3"],
                 ["fit", str(session)],
                 ["assist", str(session), "--trials", "3", "--unchecked"],
                 ["assist", str(session), "--worst-case", "--unchecked"]):
        common.run_command(common.command_argv(*args), ok=(0, 9))  # 9: a run hit a wall
    return session


def run(ctx: Context) -> list[Row]:
    with tempfile.TemporaryDirectory(prefix="rlfd-bench-report-") as tmp:
        work = Path(tmp)
        session = _session(work)
        out = work / "single"

        def fresh_out() -> None:
            shutil.rmtree(out, ignore_errors=True)

        single = common.time_command(common.command_argv("report", str(session), "--out",
                                                         str(out)),
                                     ctx.repeats(5, 1), warmup=0, before=fresh_out)
        pages = len(list(out.glob("*.pdf")))
        n = 2 if ctx.quick else BATCH_SIZE
        batch_dir = work / "batch"
        batch_dir.mkdir()
        for i in range(n):
            shutil.copyfile(session, batch_dir / f"session_{i:02d}.h5")
        batch_out = work / "batch-out"

        def fresh_batch() -> None:
            shutil.rmtree(batch_out, ignore_errors=True)

        batch = common.time_command(common.command_argv("report", str(batch_dir), "--out",
                                                        str(batch_out)),
                                    ctx.repeats(2, 1), warmup=0, before=fresh_batch)
        made = len(list(batch_out.glob("session_*.pdf")))
        cpu = []
        for _ in range(ctx.repeats(3, 1)):
            fresh_out()
            cpu.append(_rusage_run(common.command_argv("report", str(session), "--out",
                                                       str(out)))[1])
        memory = []
        sizes = MEMORY_RUNS[:2] if ctx.quick else MEMORY_RUNS
        for runs in sizes:
            big = work / f"runs_{runs}.h5"
            shutil.copyfile(session, big)
            common.run_command(common.command_argv("assist", str(big), "--unchecked",
                                                   "--trials", str(runs - 3), "--seed", "9"),
                               ok=(0, 9))  # 9: a simulated run touched a wall (stored)
            shutil.rmtree(work / "mem", ignore_errors=True)
            memory.append(_rusage_run([sys.executable, "-m", "rlfd_cli", "report", str(big),
                                       "--out", str(work / "mem")]))
    med_single, med_batch = common.median(single), common.median(batch)
    projected = med_batch * BATCH_SIZE / n
    (_, _, mem_lo), (_, _, mem_hi) = memory[-2], memory[-1]
    per_run = (mem_hi - mem_lo) / (sizes[-1] - sizes[-2])
    return [
        Row(name="report.single", measured=common.fmt_median_min(single),
            target=f"<= {SINGLE_TARGET_S:g} s", status=common.verdict(med_single,
                                                                      SINGLE_TARGET_S),
            notes=common.join_notes(f"CLI wall time incl. imports; CPU {min(cpu):.2f} s "
                                    f"(min of {len(cpu)}); {pages} PDF + JSON; 5 demos, "
                                    "3 alone, 3 assisted, 4 worst case"),
            value=med_single, unit="s", samples=single),
        Row(name="report.memory_per_run", measured=f"{per_run:.2f} MB/run",
            target=f"<= {MEMORY_PER_RUN_TARGET_MB:g} MB/run",
            status=common.verdict(per_run, MEMORY_PER_RUN_TARGET_MB),
            notes=common.join_notes(
                f"growth from {sizes[-2]} to {sizes[-1]} runs; "
                + "; ".join(f"{r} runs (+4 worst case): peak RSS {m:.0f} MB, {w:.1f} s wall, "
                            f"{c:.1f} s CPU" for r, (w, c, m) in zip(sizes, memory,
                                                                     strict=True))),
            value=per_run, unit="MB/run"),
        Row(name=f"report.batch_{n}", measured=common.fmt_median_min(batch),
            target=f"<= {BATCH_TARGET_S:g} s for {BATCH_SIZE}",
            status=common.verdict(projected, BATCH_TARGET_S),
            notes=common.join_notes(
                f"{made} reports + cohort.csv/pdf, 2 worker processes; "
                f"{med_batch / n:.2f} s per session"
                + ("" if n == BATCH_SIZE else f"; projected {projected:.1f} s for "
                                               f"{BATCH_SIZE} (quick mode)")),
            value=projected, unit="s", samples=batch),
    ]

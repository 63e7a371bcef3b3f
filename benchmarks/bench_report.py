"""Group ``report``: ``rlfd report`` on one session (PDF + JSON) and on a batch of 50 sessions
(both cores), through the CLI as a clinical engineer runs it; and the peak memory of one
report against the number of runs in the session (the figures keep each run's thinned
drawn series only, so memory must not grow with the runs' samples).

Timings are wall time of the whole CLI process (imports included); the CPU time of the
single report is printed beside it, since on a shared, loaded machine wall time also
counts the time the process waited for a core. The CLI runs with Python's bytecode cache
(in a temporary folder: PYTHONPYCACHEPREFIX), as an installed rlfd does, even when the
environment sets PYTHONDONTWRITEBYTECODE (compiling rlfd's modules on every start costs
about 0.4 s).

``report.phases`` splits one report's CPU time, in a fresh process, into imports,
reading and verifying the session with its metrics, building each page's figure and
saving it (with the page's garbage collection, as ``report.page_writer.save_pages`` collects);
the saving is timed twice in that process, with the report's text in the PDF core fonts
(report/pdf_text.py, what rlfd writes) and with matplotlib's own PDF text (DejaVu Sans
laid out glyph by glyph), alternately, so that the two share the load.

Before and after in one run: with ``RLFD_BENCH_BASE_SRC`` set to a folder holding another
rlfd's ``rlfd_cli`` package (``git archive REV src | tar -x -C DIR``, then DIR/src), the
single report's CPU and the batch are also timed with that rlfd first on PYTHONPATH, each
base run right after the matching current one (so both see the same load): rows
``report.single_vs_base`` and ``report.batch_vs_base``."""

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

#: One report's phases, in a fresh process (argv: session, repeats): CPU seconds (process
#: time) of the imports, session_report, each page's build and its save with each text
#: path; printed as one JSON object.
PHASES_SCRIPT = r"""
import gc, json, sys, time
from pathlib import Path
t0 = time.process_time()
import rlfd_cli.cli
from rlfd_cli.report.cohort import import_report_modules
import_report_modules(False)  # as rlfd report imports them (the collector off)
from rlfd_cli.workflow.reporting import session_report
import matplotlib.pyplot as plt
from matplotlib.backends.backend_pdf import PdfPages
from rlfd_cli.report import page_writer, pdf
from rlfd_cli.report.pdf_text import BACKEND
out = {"import": time.process_time() - t0}
t = time.process_time()
doc, data = session_report(Path(sys.argv[1]), None, with_progress=True)
out["read"] = time.process_time() - t
build, save = [], {"core": [], "matplotlib": []}
for k in range(int(sys.argv[2])):
    for which, backend in (("core", BACKEND), ("matplotlib", "pdf"))[::1 if k % 2 else -1]:
        with plt.rc_context(pdf.REPORT_RC), PdfPages(sys.argv[3]) as pages:
            t = time.process_time()
            plan, origin, where = pdf.report_plan(doc, data)  # builds page 1 (its figures)
            planned = time.process_time() - t
            builds, saves = [], []
            gc.disable()  # as save_pages: one collection after each page
            for i, page in enumerate(plan):
                t = time.process_time()
                fig = page if isinstance(page, plt.Figure) else page()
                pdf.add_footer(fig, origin, where, i + 1, len(plan))
                builds.append(time.process_time() - t + (planned if i == 0 else 0.0))
                t = time.process_time()
                fig.savefig(pages, format="pdf", backend=backend)
                plt.close(fig)
                del fig
                gc.collect(page_writer.PAGE_COLLECTION)
                saves.append(time.process_time() - t)
            gc.enable()
            t = time.process_time()
        saves.append(time.process_time() - t)  # the file's end: fonts, the page tree
        build.append(builds)
        save[which].append(saves)
out["build"], out["save"] = build, save
print(json.dumps(out))
"""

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
#: Earlier visits beside the session whose report's cost per visit is measured (quick: 2).
EARLIER_VISITS = 6


BASE_ENV = "RLFD_BENCH_BASE_SRC"


def _base_env() -> dict[str, str] | None:
    """The environment that runs the rlfd of RLFD_BENCH_BASE_SRC (None: not set)."""
    base = os.environ.get(BASE_ENV)
    if not base:
        return None
    if not (Path(base) / "rlfd_cli" / "__init__.py").is_file():
        raise SystemExit(f"{BASE_ENV}={base}: no rlfd_cli package there")
    return {**os.environ, "PYTHONPATH": os.pathsep.join(
        [base, *filter(None, [os.environ.get("PYTHONPATH")])])}


def _rusage_run(argv: list[str], env: dict[str, str] | None = None,
                ) -> tuple[float, float, float]:
    """(wall s, CPU s, peak RSS MB) of one process (and its children: the batch's workers
    are waited for by it, so their CPU is counted; ``env``: else this process's)."""
    start = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env={**(os.environ if env is None else env), "MPLBACKEND": "Agg"})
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


def _visits(session: Path, folder: Path, count: int) -> Path:
    """A chain of ``count`` visits after ``session`` in ``folder`` (each ``record
    --continue-from`` the one before, then 3 assisted runs), with ``session`` as the first;
    returns the last, whose report compares it with all the earlier ones beside it."""
    folder.mkdir()
    previous = folder / "visit_00.h5"
    shutil.copyfile(session, previous)
    for i in range(1, count + 1):
        visit = folder / f"visit_{i:02d}.h5"
        common.run_command(common.command_argv("record", str(visit), "--continue-from",
                                               str(previous)))
        common.run_command(common.command_argv("assist", str(visit), "--unchecked",
                                               "--trials", "3", "--seed", str(i)), ok=(0, 9))
        previous = visit
    return previous


def _phases(session: Path, work: Path, repeats: int) -> dict:
    import json

    proc = subprocess.run([sys.executable, "-c", PHASES_SCRIPT, str(session), str(repeats),
                           str(work / "phases.pdf")], capture_output=True, text=True,
                          check=True, env={**os.environ, "MPLBACKEND": "Agg"})
    return json.loads(proc.stdout)


def _phase_rows(phases: dict) -> list[Row]:
    import numpy as np

    build = np.median(np.array(phases["build"]), axis=0)  # per page
    core, mpl = (np.median(np.array(phases["save"][k]), axis=0)
                 for k in ("core", "matplotlib"))
    pages = " ".join(f"p{i + 1} {b:.2f}+{c:.2f}"
                     for i, (b, c) in enumerate(zip(build, core[:-1], strict=True)))
    total = phases["import"] + phases["read"] + build.sum() + core.sum()
    return [
        Row(name="report.phases", measured=f"{total:.2f} s CPU", target="-", status="INFO",
            notes=f"one report, fresh process: imports {phases['import']:.2f} s, read, verify "
                  f"and metrics {phases['read']:.2f} s, build {build.sum():.2f} s, save "
                  f"{core.sum():.2f} s (incl. the file's end {core[-1]:.2f} s); per page "
                  f"build+save: {pages} (median of {len(phases['build'])})"),
        Row(name="report.save_text_core_vs_matplotlib", measured=f"{core.sum():.2f} s vs "
            f"{mpl.sum():.2f} s", target="-", status="INFO",
            notes=f"every page's save, same process, alternately: text in the PDF core fonts "
                  f"(rlfd) against matplotlib's DejaVu Sans path; {mpl.sum() / core.sum():.1f}x"),
    ]


def run(ctx: Context) -> list[Row]:
    saved_env = {k: os.environ.get(k)
                 for k in ("PYTHONDONTWRITEBYTECODE", "PYTHONPYCACHEPREFIX")}
    with tempfile.TemporaryDirectory(prefix="rlfd-bench-report-") as tmp:
        os.environ.pop("PYTHONDONTWRITEBYTECODE", None)  # as installed: bytecode cached
        os.environ["PYTHONPYCACHEPREFIX"] = str(Path(tmp) / "pycache")
        try:
            return _run(ctx, Path(tmp))
        finally:
            for key, value in saved_env.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value


def _run(ctx: Context, work: Path) -> list[Row]:
    session = _session(work)
    out = work / "single"

    def fresh_out() -> None:
        shutil.rmtree(out, ignore_errors=True)

    single = common.time_command(common.command_argv("report", str(session), "--out",
                                                     str(out)),
                                 ctx.repeats(5, 1), warmup=1, before=fresh_out)
    phases = _phases(session, work, ctx.repeats(3, 1))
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
    base_env = _base_env()
    single_argv = common.command_argv("report", str(session), "--out", str(out))
    cpu, base_cpu = [], []
    for _ in range(ctx.repeats(3, 1)):
        for env, into in ((None, cpu), (base_env, base_cpu)) if base_env else ((None, cpu),):
            fresh_out()
            into.append(_rusage_run(single_argv, env)[1])
    base_rows = []
    if base_env is not None:
        batch_argv = common.command_argv("report", str(batch_dir), "--out", str(batch_out))
        now, then = [], []
        for _ in range(ctx.repeats(2, 1)):
            for env, into in ((None, now), (base_env, then)):
                fresh_batch()
                into.append(_rusage_run(batch_argv, env)[:2])
        base = os.environ[BASE_ENV]
        base_rows = [
            Row(name="report.single_vs_base", measured=f"{min(cpu):.2f} s vs "
                f"{min(base_cpu):.2f} s CPU", target="-", status="INFO",
                notes=f"one report's CPU (min of {len(cpu)}), this rlfd against {base}, "
                      f"interleaved; medians {common.median(cpu):.2f} vs "
                      f"{common.median(base_cpu):.2f} s"),
            Row(name=f"report.batch_{n}_vs_base", measured=" vs ".join(
                f"{min(w for w, _ in runs):.1f} s" for runs in (now, then)),
                target="-", status="INFO",
                notes=f"wall (min of {len(now)}) of the batch of {n}, this rlfd against "
                      f"{base}, interleaved; CPU incl. workers "
                      + " vs ".join(f"{min(c for _, c in runs):.1f} s" for runs in (now, then))),
        ]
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
    visits = 2 if ctx.quick else EARLIER_VISITS
    last = _visits(session, work / "visits", visits)
    visits_out = work / "visits-out"
    with_history = common.time_command(
        common.command_argv("report", str(last), "--out", str(visits_out)),
        ctx.repeats(3, 1), warmup=0, before=lambda: shutil.rmtree(visits_out,
                                                                  ignore_errors=True))
    med_single, med_batch = common.median(single), common.median(batch)
    per_visit = (common.median(with_history) - med_single) / visits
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
        Row(name=f"report.earlier_visits_{visits}", measured=common.fmt_median_min(
            with_history), target="-", status="INFO",
            notes=f"one report of the last of {visits + 1} visits of a patient, the earlier "
                  f"{visits} beside it (each read for progress over visits, 3 assisted runs "
                  f"each): {per_visit:.2f} s more per earlier visit than report.single"),
        *_phase_rows(phases),
        *base_rows,
    ]

"""Commit cost against session size: time and peak memory of one small commit on sessions
holding 10, 100 and 1000 assisted runs. Run on demand (never in the test suite):

    python benchmarks/bench_commit.py                 # 10, 100, 1000 runs
    python benchmarks/bench_commit.py --runs 10,100   # other sizes
    python benchmarks/bench_commit.py --keep DIR      # keep the sessions in DIR

    # before/after: the same script against another tree's code
    PYTHONPATH=/path/to/other/src python benchmarks/bench_commit.py

The base session is made by the CLI under test (3 simulated demonstrations, ``fit --k 3``,
``assist --trials 10``), so its runs are stored as that version stores them; larger ones
copy its runs inside the file (HDF5 object copy, so the stored bytes are those rlfd wrote)
and reseal it, which is much faster than simulating 1000 runs. Each command runs as its own
``python -m rlfd_cli`` process; peak memory is its maximum resident set size (``wait4``),
time is wall-clock and CPU time (user + system; less sensitive to a busy machine) is the
process's, each the best of ``--repeats``; load is the 1-minute load average after it (the
machine may be shared: compare rows of one run). Measured:

* ``inspect --verify``: reads and checks everything, writes nothing: what a writer checks
  before its first change on a file no rlfd writer has marked (docs/session-format.md);
* ``record --from-csv``, first commit: adds one 20-sample trial (the smallest commit) to a
  file whose state no writer has marked (its lock file removed first, as after a copy or an
  edit by another tool), so the writer checks it in full;
* ``record --from-csv``, next commit: the same on the state the previous commit marked;
* ``assist --trials 1``, next commit: simulates and adds one run (about 12 s of 1 kHz data).
"""

from __future__ import annotations

import argparse
import itertools
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "profiles" / "paper.yaml"
TASK = ROOT / "sample_data" / "task_two_gaps.yaml"
TRIALS = itertools.count(1)
CSV = "t,x1,x2\n" + "".join(f"{i / 50!r},{0.004 * i!r},{0.002 * i!r}\n" for i in range(20))


def cli(*args: str | Path, cwd: Path) -> tuple[float, float, float, str]:
    """Run ``python -m rlfd_cli ARGS``: (wall seconds, peak RSS in MB, CPU seconds, stderr)."""
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "rlfd_cli", *map(str, args)], cwd=cwd,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "MPLBACKEND": "Agg"})
    err = proc.stderr.read() if proc.stderr else ""
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - start
    code = os.waitstatus_to_exitcode(status)
    proc.returncode = code
    if code != 0 and not (code == 9 and args[0] == "assist"):  # 9: a run touched a wall
        raise SystemExit(f"rlfd {' '.join(map(str, args))} failed ({code}): {err}")
    return seconds, usage.ru_maxrss / 1024, usage.ru_utime + usage.ru_stime, err


def base_session(folder: Path) -> Path:
    path = folder / "base.h5"
    cli("record", path, "--profile", PROFILE, "--task", TASK, "--trials", "3", "--seed", "1",
        cwd=folder)
    cli("fit", path, "--k", "3", cwd=folder)
    # --unchecked: a benchmark fixture, not a patient (the safety gate would want a check)
    cli("assist", path, "--unchecked", "--trials", "10", "--seed", "2", cwd=folder)
    return path


def grow(base: Path, target: Path, runs: int) -> None:
    """``target``: ``base`` with its runs copied until it holds ``runs`` of them."""
    from rlfd_cli.files.sealing import seal_all

    shutil.copyfile(base, target)
    with h5py.File(target, "r+") as h5:
        group = h5["assistance"]
        have = sorted(group)
        for n in range(len(have) + 1, runs + 1):
            source = have[(n - 1) % len(have)]
            group.copy(source, f"run_{n:03d}")
            group[f"run_{n:03d}"].attrs["run_index"] = n - 1
        group.attrs["last_run"] = runs
        seal_all(h5)


def measure(session: Path, folder: Path, label: str, repeats: int) -> list[list[str]]:
    lock = session.with_name(f".{session.name}.lock")
    rows = []
    for what, args, first in (
            ("inspect --verify (read only)", ("inspect", session, "--verify"), False),
            ("record --from-csv, first commit (full check)", ("record", session,
                                                              "--from-csv"), True),
            ("record --from-csv, next commit", ("record", session, "--from-csv"), False),
            ("assist --trials 1, next commit",
             ("assist", session, "--unchecked", "--trials", "1"), False)):
        samples = []
        for _ in range(repeats):
            extra: tuple[str, ...] = ()
            if first:  # no writer has marked this state: as after a copy or another tool
                lock.unlink(missing_ok=True)
            if args[0] == "record":
                n = next(TRIALS)  # every trial is new (rlfd refuses a repeated import)
                csv = folder / f"new_{label}_{n}.csv"
                csv.write_text(CSV.replace("0.004", f"0.004{n:03d}"))
                extra = (str(csv),)
            samples.append(cli(*args, *extra, cwd=folder)[:3])
        size = session.stat().st_size / 2**20
        best = min(s[0] for s in samples)
        peak = max(s[1] for s in samples)
        cpu = min(s[2] for s in samples)
        rows.append([label, f"{size:.0f}", what, f"{best:.2f}", f"{cpu:.2f}", f"{peak:.0f}",
                     f"{os.getloadavg()[0]:.2f}"])
        print(" | ".join(rows[-1]), flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default="10,100,1000", help="comma-separated run counts")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--keep", type=Path, default=None)
    args = parser.parse_args()
    counts = [int(x) for x in args.runs.split(",")]
    folder = args.keep or Path(tempfile.mkdtemp(prefix="rlfd-bench-commit-"))
    folder.mkdir(parents=True, exist_ok=True)
    print(f"sessions in {folder}; load {os.getloadavg()[0]:.2f}", flush=True)
    base = base_session(folder)
    header = ["stored runs", "session MB", "command", "time s (best)", "CPU s (best)",
              "peak RSS MB", "load"]
    print(" | ".join(header), flush=True)
    table = []
    for runs in counts:
        session = folder / f"s{runs}.h5"
        grow(base, session, runs)
        table += measure(session, folder, str(runs), args.repeats)
    widths = [max(len(r[i]) for r in [header, *table]) for i in range(len(header))]
    print()
    for row in [header, ["-" * w for w in widths], *table]:
        print(" | ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)))
    print(f"load at the end {os.getloadavg()[0]:.2f}")
    if args.keep is None:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()

"""Shared pieces of the benchmark groups: timing, result rows, and the fixtures they all use.

Timing rules (the machine is small, shared and noisy):

* every measurement is repeated; rows report the median and the minimum (or p50/p99 for
  per-tick costs), and PASS/MISS is judged on the median (the typical cost), with a note when
  the minimum would have judged otherwise;
* comparisons are ratios of numbers measured in the same run, never against stored numbers;
* ``gc.collect()`` runs before each timed call (untimed) so that one call does not pay for
  the previous one's garbage.
"""

from __future__ import annotations

import cProfile
import gc
import io
import os
import pstats
import shutil
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TASK_FILE = ROOT / "sample_data" / "task_two_gaps.yaml"
PROFILE_FILE = ROOT / "profiles" / "paper.yaml"

#: Demonstrations used by every group: seed 0, run indices 0..4 (5 trials x ~10 s x 1 kHz).
DEMO_SEED = 0
N_DEMOS = 5
#: Seed of the simulated patient in the assisted runs.
ASSIST_SEED = 0


# -- results ------------------------------------------------------------------------------


@dataclass
class Row:
    """One line of the results table.

    ``value`` is the number the target is about, in ``unit``; ``status`` is PASS, MISS or
    INFO (a reference or context row without a target of its own).
    """

    name: str
    measured: str
    target: str
    status: str
    notes: str = ""
    value: float | None = None
    unit: str = ""
    samples: list[float] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class Context:
    """What a group gets from ``run.py``: the mode, and a place for long details (profiles)."""

    quick: bool = False
    profile: bool = False
    details: dict[str, Any] = field(default_factory=dict)

    def repeats(self, full: int, quick: int) -> int:
        return quick if self.quick else full

    def explain(self, status: str) -> bool:
        """Whether to collect evidence (profiles, breakdowns): on a MISS, always with
        ``--profile``, and always in the quick smoke run (so that no evidence path can rot
        unseen)."""
        return status == "MISS" or self.profile or self.quick

    def detail(self, key: str, text: Any) -> None:
        """Keep a long piece of evidence (profile, breakdown) for the report and the JSON."""
        self.details[key] = text


# -- timing -------------------------------------------------------------------------------


def time_calls(fn: Callable[[], Any], repeats: int, warmup: int = 1) -> list[float]:
    """Wall time (s) of ``repeats`` calls of ``fn`` after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeats):
        gc.collect()
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return samples


def command_argv(*args: str) -> list[str]:
    """The installed ``rlfd`` console script with ``args`` (``python -m rlfd_cli`` if absent)."""
    script = shutil.which("rlfd")
    return [script, *args] if script else [sys.executable, "-m", "rlfd_cli", *args]


def run_command(argv: Sequence[str], cwd: Path = ROOT,
                ok: Sequence[int] = (0,)) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(list(argv), cwd=cwd, capture_output=True, text=True, check=False)
    if proc.returncode not in ok:
        raise RuntimeError(f"{' '.join(argv)} exited with {proc.returncode}:\n{proc.stderr}")
    return proc


def time_command(argv: Sequence[str], repeats: int, warmup: int = 1,
                 before: Callable[[], Any] | None = None, cwd: Path = ROOT) -> list[float]:
    """Wall time (s) of a subprocess, start to exit, ``repeats`` times after ``warmup``.

    ``before`` runs untimed before each run (e.g. to copy a fresh input file).
    """
    samples = []
    for k in range(warmup + repeats):
        if before is not None:
            before()
        start = time.perf_counter()
        run_command(argv, cwd)
        elapsed = time.perf_counter() - start
        if k >= warmup:
            samples.append(elapsed)
    return samples


@dataclass(frozen=True)
class ImportTimes:
    """``python -X importtime`` of one command: (cumulative us, self us, module, depth)."""

    entries: list[tuple[int, int, str, int]]

    @property
    def total_s(self) -> float:
        """Time spent importing, s: the sum over top-level imports (depth 0)."""
        return sum(cum for cum, _, _, depth in self.entries if depth == 0) * 1e-6

    def by_package(self) -> dict[str, float]:
        """s spent importing each top-level package (from the depth-0 imports), largest first."""
        out: dict[str, float] = {}
        for cum, _, name, depth in self.entries:
            if depth == 0:
                key = name.split(".")[0]
                out[key] = out.get(key, 0.0) + cum * 1e-6
        return dict(sorted(out.items(), key=lambda kv: -kv[1]))

    def packages(self) -> set[str]:
        return {name.split(".")[0] for _, _, name, _ in self.entries}

    def top(self, n: int = 12, depth: int | None = None) -> str:
        chosen = [e for e in self.entries if depth is None or e[3] <= depth]
        return "\n".join(f"{cum / 1e3:8.1f} ms cumulative {own / 1e3:7.1f} ms self  {name}"
                         for cum, own, name, _ in sorted(chosen, reverse=True)[:n])


def import_times(*args: str, cwd: Path = ROOT) -> ImportTimes:
    """Run ``python -X importtime -m rlfd_cli ARGS`` (must succeed) and parse its report."""
    proc = run_command([sys.executable, "-X", "importtime", "-m", "rlfd_cli", *args], cwd)
    entries = []
    for line in proc.stderr.splitlines():
        fields = line.removeprefix("import time:").split("|")
        if not line.startswith("import time:") or len(fields) != 3:
            continue
        try:
            own_us, cumulative_us = int(fields[0]), int(fields[1])
        except ValueError:  # the header line
            continue
        name = fields[2].rstrip()
        depth = (len(name) - len(name.lstrip(" ")) - 1) // 2
        entries.append((cumulative_us, own_us, name.strip(), depth))
    return ImportTimes(entries)


def median(samples: Sequence[float]) -> float:
    return float(np.median(samples))


def fmt_time(seconds: float) -> str:
    """Seconds with a readable unit (s, ms, us)."""
    if seconds >= 1.0:
        return f"{seconds:.2f} s"
    if seconds >= 1e-3:
        return f"{seconds * 1e3:.1f} ms"
    return f"{seconds * 1e6:.1f} us"


def fmt_median_min(samples: Sequence[float]) -> str:
    return f"{fmt_time(median(samples))} (min {fmt_time(min(samples))}, n={len(samples)})"


def verdict(value: float, limit: float, *, higher_is_better: bool = False) -> str:
    ok = value >= limit if higher_is_better else value <= limit
    return "PASS" if ok else "MISS"


def min_disagrees(samples: Sequence[float], limit: float) -> str:
    """A note when the median and the minimum of a timing land on opposite sides of a limit."""
    med, low = median(samples), min(samples)
    if med > limit >= low:
        return "median misses but min passes: load-sensitive on this shared machine"
    return ""


def join_notes(*parts: str) -> str:
    return "; ".join(p for p in parts if p)


def load_average() -> tuple[float, float, float]:
    return os.getloadavg()


def profile_call(fn: Callable[[], Any], top: int = 20, sort: str = "tottime") -> str:
    """cProfile of one call of ``fn``: the ``top`` functions by ``sort``, paths shortened."""
    profiler = cProfile.Profile()
    profiler.enable()
    fn()
    profiler.disable()
    out = io.StringIO()
    stats = pstats.Stats(profiler, stream=out)
    stats.strip_dirs().sort_stats(sort).print_stats(top)
    lines = out.getvalue().splitlines()
    # Drop pstats' preamble up to the column header; keep the totals line.
    header = next((i for i, line in enumerate(lines) if "ncalls" in line), 0)
    total = next((line.strip() for line in lines if "function calls" in line), "")
    return "\n".join([total, *lines[header:]]).rstrip()


# -- fixtures -----------------------------------------------------------------------------


@cache
def task() -> Any:
    from rlfd_cli.files.task import load_task

    return load_task(TASK_FILE).task


@cache
def profile() -> Any:
    from rlfd_cli.files.profile import load_profile

    return load_profile(PROFILE_FILE).profile


@cache
def demonstrations() -> tuple[Any, ...]:
    """The 5 simulated cooperative demonstrations (TrialLog: t (n,), position (n, 2))."""
    from rlfd_cli.sim.scenarios import simulate_demonstration

    return tuple(simulate_demonstration(task(), DEMO_SEED, i) for i in range(N_DEMOS))


def demo_arrays() -> tuple[list[np.ndarray], list[np.ndarray]]:
    demos = demonstrations()
    return [d.t for d in demos], [d.position for d in demos]


def fit_options() -> Any:
    from rlfd_cli.model.pipeline import FitOptions

    return FitOptions()


def fit() -> Any:
    """One call of the pipeline under test: default FitOptions on the 5 demonstrations."""
    from rlfd_cli.model.pipeline import fit_demonstrations

    times, positions = demo_arrays()
    p = profile()
    return fit_demonstrations(times, positions, f_max=p.f_max, k_max=p.k_max, tau=p.tau,
                              options=fit_options())


@cache
def fitted() -> Any:
    return fit()


@cache
def limits() -> Any:
    """The safety limits ``rlfd assist`` uses by default for this task and profile."""
    from rlfd_cli.workflow.assisting import AssistOptions, safety_limits

    schedule = fitted().schedule
    return safety_limits(AssistOptions(), schedule.k_max, schedule.f_max, task())


@cache
def table() -> Any:
    from rlfd_cli.control.tnvic import control_table

    return control_table(fitted().schedule, limits())


def assisted(indices: list[int], side_by_side: bool) -> list[Any]:
    """Assisted runs of the simulated patient with the fitted schedule (what rlfd assist runs)."""
    from rlfd_cli.sim.scenarios import simulate_assisted

    return simulate_assisted(table(), limits(), task(), fitted().schedule.f_max, ASSIST_SEED,
                             indices, side_by_side=side_by_side)


def simulated_seconds(logs: Sequence[Any]) -> float:
    """Total simulated time (s) of closed-loop logs (up to each run's end or stop)."""
    return float(sum(log.t.shape[0] for log in logs)) * fitted().schedule.dt


#: Characters per line of a table's notes column.
NOTES_WIDTH = 100


def format_table(rows: list[Row]) -> str:
    """Fixed-width table; long notes wrap under the notes column."""
    head = ("name", "measured", "target", "status", "notes")
    cells = [(r.name, r.measured, r.target, r.status, r.notes) for r in rows]
    widths = [max(len(head[i]), *(len(c[i]) for c in cells)) for i in range(4)]
    indent = sum(widths) + 3 * 4
    lines = [" | ".join(h.ljust(w) for h, w in zip(head[:4], widths, strict=True)) + " | notes",
             "-+-".join("-" * w for w in widths) + "-+-" + "-" * 40]
    for c in cells:
        wrapped = textwrap.wrap(c[4], NOTES_WIDTH) or [""]
        lines.append(" | ".join(v.ljust(w) for v, w in zip(c[:4], widths, strict=True))
                     + " | " + wrapped[0])
        lines += [" " * indent + "   " + more for more in wrapped[1:]]
    return "\n".join(lines)

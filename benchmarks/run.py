"""rlfd benchmarks: the single entry point.

    python benchmarks/run.py                 # everything, full repeats (a few minutes)
    python benchmarks/run.py --quick         # smoke run: fewer repeats, subsampled references
    python benchmarks/run.py --only gmr      # one group (repeat --only, or comma-separate)
    python benchmarks/run.py --list          # the groups

Prints evidence (profiles, breakdowns) for missed targets, then one table
(name | measured | target | status | notes), and writes it with the raw samples to
benchmarks/results/latest.json. Timings are never asserted: this is not part of the tests.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import bench_batch
import bench_check
import bench_cli
import bench_fit
import bench_gmr
import bench_report
import bench_tick
import bench_tpgmm
import bench_trial
import common
from common import Context, Row

GROUPS = {m.NAME: m for m in (bench_fit, bench_gmr, bench_cli, bench_tick, bench_trial,
                              bench_batch, bench_check, bench_report, bench_tpgmm)}
RESULTS = Path(__file__).resolve().parent / "results" / "latest.json"


def _parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python benchmarks/run.py",
                                     description="Run the rlfd benchmarks and print a table.")
    parser.add_argument("--quick", action="store_true",
                        help="fewer repeats and subsampled reference runs (smoke run)")
    parser.add_argument("--only", action="append", metavar="NAME", default=[],
                        help=f"run only these groups ({', '.join(GROUPS)}); repeatable or "
                             "comma-separated")
    parser.add_argument("--profile", action="store_true",
                        help="collect the evidence (cProfile, breakdowns) even for targets met")
    parser.add_argument("--list", action="store_true", help="list the groups and exit")
    parser.add_argument("--json", type=Path, default=RESULTS, metavar="PATH",
                        help="where to write the results (default "
                             "benchmarks/results/latest.json)")
    args = parser.parse_args(argv)
    names = [n.strip() for item in args.only for n in item.split(",") if n.strip()]
    unknown = [n for n in names if n not in GROUPS]
    if unknown:
        parser.error(f"unknown group(s) {', '.join(unknown)}; choose from {', '.join(GROUPS)}")
    args.groups = names or list(GROUPS)
    return args


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True,
                              check=False).stdout.strip()
    except OSError:
        return "load average: {:.2f}, {:.2f}, {:.2f}".format(*common.load_average())


def _machine() -> dict[str, Any]:
    import numpy
    import scipy
    import sklearn

    try:
        import gmr

        gmr_version = gmr.__version__
    except ImportError:
        gmr_version = None
    return {"python": platform.python_version(), "platform": platform.platform(),
            "cpus": os.cpu_count(), "numpy": numpy.__version__, "scipy": scipy.__version__,
            "scikit-learn": sklearn.__version__, "gmr": gmr_version}


def _source() -> dict[str, Any]:
    """Which code was measured: HEAD, the src files that differ from it, a hash of src/."""
    def git(*args: str) -> str:
        try:
            return subprocess.run(["git", *args], cwd=common.ROOT, capture_output=True,
                                  text=True, check=False).stdout.strip()
        except OSError:
            return ""

    digest = hashlib.sha256()
    for path in sorted((common.ROOT / "src").rglob("*.py")):
        digest.update(str(path.relative_to(common.ROOT)).encode() + b"\0" + path.read_bytes())
    return {"head": git("rev-parse", "HEAD"),
            "src_changes": git("status", "--porcelain", "--", "src").splitlines(),
            "src_sha256": digest.hexdigest()}


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    if args.list:
        for name, module in GROUPS.items():
            print(f"{name:8s} {module.DESCRIPTION}")
        return 0
    ctx = Context(quick=args.quick, profile=args.profile)
    started = datetime.now(UTC)
    uptime_start = _uptime()
    source = _source()
    print(f"rlfd benchmarks ({'quick' if args.quick else 'full'}): {', '.join(args.groups)}")
    print(f"start: {uptime_start}")
    print(f"code: HEAD {source['head'][:10]}, {len(source['src_changes'])} changed src file(s)"
          f", src sha256 {source['src_sha256'][:12]}")
    rows: list[Row] = []
    groups: dict[str, Any] = {}
    for name in args.groups:
        load_before = common.load_average()
        start = time.perf_counter()
        print(f"[{name}] {GROUPS[name].DESCRIPTION} ...", flush=True)
        group_rows = GROUPS[name].run(ctx)
        elapsed = time.perf_counter() - start
        rows += group_rows
        groups[name] = {"seconds": elapsed, "loadavg_before": load_before,
                        "loadavg_after": common.load_average()}
        for row in group_rows:
            print(f"    {row.name}: {row.measured} [{row.status}]", flush=True)
    uptime_end = _uptime()

    for key, text in ctx.details.items():
        print(f"\n== {key} ==\n{text}")
    print(f"\nend: {uptime_end}\n")
    print(common.format_table(rows))
    missed = [r.name for r in rows if r.status == "MISS"]
    print(f"\n{sum(r.status == 'PASS' for r in rows)} PASS, {len(missed)} MISS"
          + (f" ({', '.join(missed)})" if missed else ""))

    args.json.parent.mkdir(parents=True, exist_ok=True)
    ignore = args.json.parent / ".gitignore"
    if not ignore.exists():
        ignore.write_text("*.json\n")
    doc = {"started_utc": started.isoformat(timespec="seconds"),
           "mode": "quick" if args.quick else "full", "groups": groups,
           "uptime_start": uptime_start, "uptime_end": uptime_end, "machine": _machine(),
           "source": source,
           "rows": [r.as_dict() for r in rows], "details": ctx.details,
           "command": " ".join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])])}
    args.json.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Issue 18, "safe as learnt" on the sample layouts: a plain model fitted on each layout of a
family, checked as learnt.

For every layout L of the folder (sorted by name), through the same workflow functions as the
CLI, in a temporary session: ``rlfd record S.h5 --profile profiles/paper.yaml --task L
--trials N --seed S``, ``rlfd fit S.h5`` (defaults: DTW alignment, the held-out K rule) and
``rlfd check S.h5 --runs R --reference REF`` with every other setting at its default (no
``--tune``). Prints per layout: K, collisions / runs with the Wilson 95% interval, the goal
rate, the smallest clearance at the 0th percentile (p0, mm), the gap where runs collided, and
each gap's capacity margin (rlfd_cli.control.tuning.capacity_margins): half its opening less
the handle's reach (radius + half the wall) less f_max / k_max, the deviation of a full push
at the stiffest setting the profile allows (mm; below 0 no stiffness within k_max keeps a
full normal push on the centre line off that wall, whatever the model), and the same less
the learnt mean path's offset from the opening's centre where it crosses the wall ("at the
learnt crossing", with the offset: below 0 no stiffness keeps a full push off the wall from
where the learnt path passes).
Usage (from the repository root):

    python experiments/layouts_as_learnt.py [--layouts sample_data/layouts] [--trials 5]
        [--seed 1] [--runs 1000] [--references progress] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from rlfd_cli.control.tuning import capacity_margins, crossing_offsets
from rlfd_cli.files.profile import load_profile
from rlfd_cli.files.task import load_task
from rlfd_cli.model.pipeline import FitOptions
from rlfd_cli.workflow.checking import CheckOptions, check_session
from rlfd_cli.workflow.fitting import fit_session
from rlfd_cli.workflow.recording import record_simulated

ROOT = Path(__file__).resolve().parents[1]
ARGV = ["experiments/layouts_as_learnt.py"]


def one_layout(path: Path, folder: Path, trials: int, seed: int, runs: int,
               references: tuple[str, ...]) -> dict[str, Any]:
    """Record, fit and check one layout; {layout, K, demos_ok, checks: {reference: ...}}."""
    profile = load_profile(ROOT / "profiles" / "paper.yaml")
    task = load_task(path)
    session = folder / f"{path.stem}.h5"
    demos = record_simulated(session, profile, task, trials=trials, seed=seed,
                             unassisted=False, argv=ARGV)
    fitted = fit_session(session, None, FitOptions(), ARGV)
    row: dict[str, Any] = {"layout": path.stem, "K": fitted.result.gmm.n_components,
                           "demos_ok": sum(d.success for d in demos), "demos": len(demos),
                           "checks": {},
                           "capacity_margin_mm": {
                               g: 1e3 * v for g, v in capacity_margins(
                                   task.task, profile.profile.f_max,
                                   profile.profile.k_max).items()},
                           "path_margin_mm": {
                               g: 1e3 * v for g, v in capacity_margins(
                                   task.task, profile.profile.f_max, profile.profile.k_max,
                                   fitted.result.schedule).items()},
                           "crossing_offset_mm": {
                               g: 1e3 * v for g, v in crossing_offsets(
                                   fitted.result.schedule, task.task).items()}}
    for reference in references:
        doc = check_session(session, CheckOptions(runs=runs, reference=reference), ARGV).doc
        row["checks"][reference] = {
            "collisions": int(doc["collisions"]), "runs": runs,
            "ci95": doc["collision_ci95"], "goal_rate": float(doc["goal_rate"]),
            "passed": bool(doc["passed"]),
            "p0_clearance_mm": 1000.0 * float(doc["min_clearance_m"]["p0"]),
            "per_gap": {g: int(v["collisions"]) for g, v in doc["per_gap_detail"].items()},
            "freedom": doc["freedom"]}
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", type=Path, default=ROOT / "sample_data" / "layouts")
    parser.add_argument("--trials", type=int, default=5, help="demonstrations per layout")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--runs", type=int, default=1000, help="rlfd check --runs")
    parser.add_argument("--references", default="progress",
                        help="comma-separated --reference values checked per layout")
    parser.add_argument("--only", nargs="*", default=None, help="layout file stems")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    references = tuple(r.strip() for r in args.references.split(",") if r.strip())
    paths = sorted(args.layouts.glob("*.yaml"))
    if args.only is not None:
        paths = [p for p in paths if p.stem in set(args.only)]
    started = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for path in paths:
            rows.append(one_layout(path, Path(tmp), args.trials, args.seed, args.runs,
                                   references))
            r = rows[-1]
            print(f"[{len(rows)}/{len(paths)}] {r['layout']} done", file=sys.stderr, flush=True)
    print(f"{'layout':<14} {'K':>2} demos | " + " | ".join(
        f"{ref}: collisions [95% CI] goal p0 mm per gap" for ref in references))
    for r in rows:
        cells = []
        for ref in references:
            c = r["checks"][ref]
            p0 = f"{c['p0_clearance_mm']:+.2f}"
            cells.append(f"{c['collisions']:>3}/{c['runs']} [{100 * c['ci95'][0]:.2f}%, "
                         f"{100 * c['ci95'][1]:.2f}%] {100 * c['goal_rate']:5.1f}% {p0} "
                         f"{c['per_gap']}")
        margin = " ".join(f"{g} {v:+.2f}" for g, v in r["capacity_margin_mm"].items())
        path = " ".join(f"{g} {v:+.2f} (off {r['crossing_offset_mm'][g]:.2f})"
                        for g, v in r["path_margin_mm"].items())
        print(f"{r['layout']:<14} {r['K']:>2} {r['demos_ok']}/{r['demos']}   | "
              + " | ".join(cells) + f" | capacity margin mm: {margin} | at the learnt "
              f"crossing: {path}")
    for ref in references:
        bad = [r["layout"] for r in rows if r["checks"][ref]["collisions"] > 3
               or r["checks"][ref]["goal_rate"] < 0.9]
        print(f"{ref}: {len(rows) - len(bad)}/{len(rows)} layouts with <= 3 collisions and "
              f"goal >= 90 %" + (f"; not: {', '.join(bad)}" if bad else ""))
    print(f"{time.perf_counter() - started:.0f} s; load average {os.getloadavg()[0]:.1f}")
    if args.json:
        args.json.write_text(json.dumps({"command": " ".join(["python", *sys.argv]),
                                         "rows": rows}, indent=1))


if __name__ == "__main__":
    main()

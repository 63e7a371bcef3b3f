"""Issue 8's measurements: K, held-out coverage and end errors on the sample session and on
the generated demonstration sets of tests/model_data.py, and the ends methods compared on
simulated demonstrations. Runs with whichever rlfd is on PYTHONPATH (so the same script
gives the numbers before and after a change). Usage, from the repository root:

    PYTHONPATH=src python experiments/model_fidelity.py [--session sample_data/session.h5]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from model_data import SETS, arrays  # noqa: E402
from rlfd_cli.files.session import read_session  # noqa: E402
from rlfd_cli.files.task import load_task  # noqa: E402
from rlfd_cli.model.pipeline import FitOptions, fit_demonstrations  # noqa: E402
from rlfd_cli.sim.scenarios import simulate_demonstration  # noqa: E402

PROFILE = {"f_max": 10.0, "k_max": 1800.0, "tau": 0.15}


def ends_errors(result, positions) -> dict[str, float]:
    mu = result.schedule.mu
    start = np.mean([p[0] for p in positions], axis=0)
    end = np.mean([p[-1] for p in positions], axis=0)
    speed = np.linalg.norm(np.diff(mu[:51], axis=0), axis=1).max() / result.schedule.dt
    return {"start_err_mm": round(1e3 * float(np.linalg.norm(mu[0] - start)), 2),
            "speed_first_50ms_mm_s": round(1e3 * speed, 1),
            "end_err_mm": round(1e3 * float(np.linalg.norm(mu[-1] - end)), 2)}


def k_table(name: str, times, positions, seed: int) -> None:
    row: dict[str, object] = {}
    for lo, hi in ((1, 12), (2, 12), (1, 20)):
        r = fit_demonstrations(times, positions, **PROFILE,
                               options=FitOptions(k_range=(lo, hi), seed=seed))
        row[f"K {lo}:{hi}"] = r.gmm.n_components
    r = fit_demonstrations(times, positions, **PROFILE, options=FitOptions(seed=seed))
    row.update(ends_errors(r, positions))
    sel = r.selection
    if getattr(sel, "coverage", None) is not None:
        j = int(np.flatnonzero(sel.k_values == sel.chosen)[0])
        row["heldout_coverage"] = [round(float(c), 3) for c in sel.coverage[j]]
    print(f"{name:22s} {json.dumps(row)}", flush=True)


def ends_comparison() -> None:
    task = load_task(ROOT / "sample_data" / "task_two_gaps.yaml").task
    for seed in (0, 7):
        demos = [simulate_demonstration(task, seed, i) for i in range(5)]
        t, x = [d.t for d in demos], [d.position for d in demos]
        for ends in ("none", "pad", "blend"):
            r = fit_demonstrations(t, x, **PROFILE, options=FitOptions(ends=ends, seed=seed))
            n = min(len(p) for p in x)
            avg = np.mean([p[:n] for p in x], axis=0)
            err = np.linalg.norm(r.schedule.mu[:n] - avg, axis=1)
            print(f"demo seed {seed} ends={ends:5s} K={r.gmm.n_components} "
                  f"{json.dumps(ends_errors(r, x))} max |mu - mean demo| "
                  f"{1e3 * err.max():.1f} mm", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--session", default=str(ROOT / "sample_data" / "session.h5"))
    parser.add_argument("--no-ends", action="store_true", help="skip the ends comparison")
    args = parser.parse_args()
    with read_session(args.session) as reader:
        trials = reader.trials("demonstrations")
    k_table("sample session", [tr.t for tr in trials], [tr.position for tr in trials], 7)
    for name, demo_set in SETS.items():
        t, x = arrays(demo_set.demos())
        k_table(name, t, x, 0)
    if not args.no_ends:
        ends_comparison()


if __name__ == "__main__":
    main()

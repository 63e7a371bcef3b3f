"""Issue 18, "faithful in space": ``rlfd fit --band aligned`` (the mean path and band from
the aligned demonstrations, ``rlfd_cli.model.aligned_band``; docs/method.md section 3b)
against the default GMR band.

* ``--paced``: the 18 paced and hesitating sets of tests/paced_demos.py, against the true
  curve and spread (targets: mean <= 2 mm, sigma_n at the pinch <= 1.5x the truth).
* ``--sessions S.h5 ...``: each session's demonstrations fitted both ways, each schedule
  checked as ``rlfd check --runs N`` checks it (pushes up to f_max, the session's task,
  seed 0): collisions, goal rate, and the smallest k_n near each gap.

Usage (from the repository root):

    python experiments/aligned_band.py --paced
    python experiments/aligned_band.py --sessions sample_data/session.h5 S5.h5 --runs 1000
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "experiments"))

from mean_path_probe import fidelity  # noqa: E402

import paced_demos  # noqa: E402
from rlfd_cli.model.pipeline import FitOptions, fit_demonstrations  # noqa: E402
from rlfd_cli.model.schedule import Schedule  # noqa: E402

PROFILE = {"f_max": 10.0, "k_max": 1800.0, "tau": 0.15}


def paced() -> None:
    met = [0, 0, 0]
    total = 0
    for n in (5, 8):
        for shape in paced_demos.SHAPES:
            for seed in (0, 1, 2):
                demos = paced_demos.make(n, shape=shape, seed=seed)
                fit = fit_demonstrations(demos.times, demos.positions, **PROFILE,
                                         options=FitOptions(band="aligned"))
                assert fit.band is not None
                h = fit.band.h_s
                dist, ratio = fidelity(fit.schedule.mu, fit.schedule.sigma, demos)
                ok = (dist <= 2.0, ratio <= 1.5)
                for i, hit in enumerate((*ok, all(ok))):
                    met[i] += hit
                total += 1
                print(f"{shape:8s} n={n} seed={seed} | h={h:4.2f} s {dist:5.2f} mm "
                      f"x{ratio:4.2f} {'ok' if all(ok) else '--'}", flush=True)
    print(f"aligned band: mean <= 2 mm on {met[0]}/{total}, band <= 1.5x on {met[1]}/{total},"
          f" both on {met[2]}/{total}")


def check_row(schedule: Schedule, task, runs: int) -> str:
    from rlfd_cli.workflow.checking import CheckOptions, make_setup, run_monte_carlo, summarise

    options = CheckOptions(runs=runs, seed=0)
    setup = make_setup(schedule, task, options)
    doc = summarise(run_monte_carlo(setup, options.seed, runs, options.workers), setup,
                    options)
    near = []
    for gap in task.gaps:
        i = int(np.argmin(np.linalg.norm(schedule.mu - np.asarray(gap.centre), axis=1)))
        near.append(f"{gap.name} {schedule.k_n[max(0, i - 300):i + 300].min():4.0f}")
    return (f"{doc['collisions']:4d}/{runs} collided, goal {doc['goal_rate']:5.1%}, "
            f"min k_n near gaps [N/m]: {', '.join(near)}")


def sessions(paths: list[Path], runs: int) -> None:
    from rlfd_cli.files.session import read_session
    from rlfd_cli.files.spec import DEMONSTRATIONS
    from rlfd_cli.files.task import task_from_text

    for path in paths:
        with read_session(path) as reader:
            trials = list(reader.trials(DEMONSTRATIONS))
            profile, _, _ = reader.profile()
            task = task_from_text(reader.task_text(), f"{path}:/task/yaml")
        times = [tr.t for tr in trials]
        positions = [tr.position for tr in trials]
        kw = {"f_max": profile.f_max, "k_max": profile.k_max, "tau": profile.tau}
        default = fit_demonstrations(times, positions, **kw, options=FitOptions())
        fit = fit_demonstrations(times, positions, **kw, options=FitOptions(band="aligned"))
        assert fit.band is not None
        aligned, h = fit.schedule, fit.band.h_s
        print(f"{path} ({len(trials)} demonstrations)", flush=True)
        print(f"  default fit (K = {default.gmm.n_components}): "
              f"{check_row(default.schedule, task, runs)}", flush=True)
        print(f"  aligned band (h = {h:.2f} s):   {check_row(aligned, task, runs)}",
              flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paced", action="store_true")
    parser.add_argument("--sessions", type=Path, nargs="*", default=[])
    parser.add_argument("--runs", type=int, default=1000)
    args = parser.parse_args()
    if args.paced:
        paced()
    if args.sessions:
        sessions(args.sessions, args.runs)


if __name__ == "__main__":
    main()

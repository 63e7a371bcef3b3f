"""Issue 18 (a): where and why a model checked as learnt collides on one sample layout.

Through the same workflow functions as the CLI, in a temporary session: ``rlfd record S.h5
--profile profiles/paper.yaml --task L --trials N --seed S``, ``rlfd fit S.h5`` and ``rlfd
check S.h5 --runs R`` (defaults). Prints, per gap, where each demonstration and the learnt
mean path cross the wall line (offset along the wall from the opening's centre, mm), sigma_n
and k_n there, and the capacity margins (rlfd_cli.control.tuning.capacity_margins: at the
centre line and at the learnt crossing); then, for every colliding run, its push, the gap,
the clearance, the time and place of the closest approach (s along the wall, n across it,
mm, on the 10 ms kept path) and its distance from the mean path (mm) against the static
deflection f_max / k_max. Usage (from the repository root):

    python experiments/collision_anatomy.py [--layout sample_data/layouts/two-gaps-v08.yaml]
        [--trials 5] [--seed 1] [--runs 1000]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from rlfd_cli.control.tuning import capacity_margins, crossing_offsets
from rlfd_cli.files.profile import load_profile
from rlfd_cli.files.session import read_session
from rlfd_cli.files.task import load_task
from rlfd_cli.geometry import swept_distance, to_gap_frame
from rlfd_cli.model.pipeline import FitOptions
from rlfd_cli.sim.montecarlo import PATH_EVERY, path_distance
from rlfd_cli.workflow.checking import CheckOptions, check_session
from rlfd_cli.workflow.fitting import fit_session
from rlfd_cli.workflow.recording import record_simulated

ROOT = Path(__file__).resolve().parents[1]
ARGV = ["experiments/collision_anatomy.py"]


def first_crossing(path: np.ndarray, gap) -> tuple[int, float] | None:
    """(tick, offset along the wall m) of the path's first crossing of the gap's wall line."""
    frame = to_gap_frame(path, gap)
    s, n = frame[:, 0], frame[:, 1]
    change = np.flatnonzero(np.signbit(n[1:]) != np.signbit(n[:-1]))
    if not change.size:
        return None
    i = int(change[0])
    frac = n[i] / (n[i] - n[i + 1]) if n[i] != n[i + 1] else 0.0
    return i, float(s[i] + frac * (s[i + 1] - s[i]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layout", type=Path,
                        default=ROOT / "sample_data" / "layouts" / "two-gaps-v08.yaml")
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--runs", type=int, default=1000)
    args = parser.parse_args()
    profile = load_profile(ROOT / "profiles" / "paper.yaml")
    loaded = load_task(args.layout)
    task, f_max, k_max = loaded.task, profile.profile.f_max, profile.profile.k_max
    with tempfile.TemporaryDirectory() as tmp:
        session = Path(tmp) / "s.h5"
        record_simulated(session, profile, loaded, trials=args.trials, seed=args.seed,
                         unassisted=False, argv=ARGV)
        fit_session(session, None, FitOptions(), ARGV)
        with read_session(session) as reader:
            schedule = reader.fitted_model().schedule
            demos = reader.trials()
        outcome = check_session(session, CheckOptions(runs=args.runs), ARGV)
    centre = capacity_margins(task, f_max, k_max)
    learnt = capacity_margins(task, f_max, k_max, schedule)
    offsets = crossing_offsets(schedule, task)
    print(f"{loaded.task.task_id}: {outcome.doc['collisions']}/{args.runs} runs collided; "
          f"a full push deflects {1e3 * f_max / k_max:.2f} mm at k_max")
    for gap in task.gaps:
        crossings = [first_crossing(d.position, gap) for d in demos]
        demo_mm = [1e3 * c[1] for c in crossings if c is not None]
        mine = first_crossing(schedule.mu, gap)
        where = ""
        if mine is not None:
            i = mine[0]
            where = (f"mean path {1e3 * mine[1]:+.2f} mm at t = {schedule.t[i]:.2f} s "
                     f"(sigma_n {1e3 * schedule.sigma_n[i]:.2f} mm, k_n {schedule.k_n[i]:.0f} "
                     "N/m)")
        print(f"gap {gap.name}: demonstrations cross at "
              f"{', '.join(f'{v:+.2f}' for v in demo_mm)} mm (mean {np.mean(demo_mm):+.2f}, "
              f"sd {np.std(demo_mm, ddof=1):.2f}); {where}; margin at the centre "
              f"{1e3 * centre[gap.name]:+.2f} mm, at the learnt crossing "
              f"{1e3 * learnt[gap.name]:+.2f} mm (offset {1e3 * offsets[gap.name]:.2f})")
    res = outcome.result
    for b in np.flatnonzero((res.clearance < 0).any(axis=1)):
        j = int(np.argmin(res.clearance[b]))
        gap = task.gaps[j]
        path = res.paths[:, b, :].astype(float)
        k = int(np.argmin(swept_distance(path, gap)))
        s, n = to_gap_frame(path[k:k + 1], gap)[0]
        away = path_distance(path[k:k + 1, 0], path[k:k + 1, 1], schedule.mu)[0]
        print(f"run {res.indices[b]:>4} {res.pushes[b].describe()}: gap {gap.name} clearance "
              f"{1e3 * res.clearance[b, j]:+.2f} mm near t = {k * PATH_EVERY * 1e-3:.2f} s at "
              f"s {1e3 * s:+.2f} n {1e3 * n:+.2f} mm, {1e3 * away:.2f} mm from the mean path")


if __name__ == "__main__":
    main()

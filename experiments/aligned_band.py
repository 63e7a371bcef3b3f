"""Issue 18, "faithful in space": ``rlfd fit --band aligned`` (the mean path and band from
the aligned demonstrations, ``rlfd_cli.model.aligned_band``; docs/method.md section 3b)
against the default GMR band.

* ``--paced``: the 18 paced and hesitating sets of tests/paced_demos.py, against the true
  curve and spread (targets: mean <= 2 mm, sigma_n at the pinch <= 1.5x the truth).
* ``--sessions S.h5 ...``: each session's demonstrations fitted both ways, each schedule
  checked as ``rlfd check --runs N`` checks it (pushes up to f_max, the session's task,
  seed 0): collisions, goal rate, and the smallest k_n near each gap.
* ``--lasa [SHAPE ...]``: the LASA human handwriting set (7 demonstrations a shape, see
  experiments/lasa_k_rules.py for the data), leave one demonstration out: each fold fitted
  both ways on the other six, and the left-out demonstration scored in space against the
  learnt tube, z = its normal offset from the nearest point of the mean path / sigma_n
  there. A calibrated band gives median |z| = 0.67 and 99.7 % within |z| <= 3; a band too
  wide gives a smaller |z| (a softer robot), one too narrow a larger one. No true curve is
  needed, and the left-out demonstration is in neither fit.

Usage (from the repository root):

    python experiments/aligned_band.py --paced
    python experiments/aligned_band.py --sessions sample_data/session.h5 S5.h5 --runs 1000
    PYTHONPATH=/tmp/lasapkg python experiments/aligned_band.py --lasa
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


def tube_z(schedule: Schedule, position: np.ndarray, every: int = 10) -> np.ndarray:
    """(N,) normal offset of each sample of ``position`` (N, 2) m from the nearest point of
    the schedule's mean path (read every ``every`` ticks), over sigma_n there."""
    mu = schedule.mu[::every]
    heading = np.gradient(mu, axis=0)
    heading /= np.maximum(np.linalg.norm(heading, axis=1, keepdims=True), 1e-12)
    normal = np.column_stack([-heading[:, 1], heading[:, 0]])
    sigma_n = schedule.sigma_n[::every]
    nearest = np.argmin(((position[:, None, :] - mu[None]) ** 2).sum(-1), axis=1)
    offset = ((position - mu[nearest]) * normal[nearest]).sum(-1)
    return offset / sigma_n[nearest]


def lasa(names: list[str]) -> None:
    import lasa_k_rules

    kw = lasa_k_rules.PROFILE
    names = names or lasa_k_rules.shapes()
    print("shape        | left-out demonstrations' median |z| and share within |z| <= 3, "
          "median over 7 folds: GMR (K) | aligned (h)")
    rows = []
    for shape in names:
        times, positions = lasa_k_rules.load(shape)
        cells: dict[str, list[tuple[float, float, float]]] = {"gmr": [], "aligned": []}
        for out in range(len(times)):
            keep = [j for j in range(len(times)) if j != out]
            for band in cells:
                fit = fit_demonstrations([times[j] for j in keep], [positions[j] for j in keep],
                                         **kw, options=FitOptions(band=band))
                z = np.abs(tube_z(fit.schedule, positions[out]))
                size = fit.gmm.n_components if fit.band is None else fit.band.h_s
                cells[band].append((float(np.median(z)), float(np.mean(z <= 3)), size))
        g, a = (np.median(np.array(cells[b]), axis=0) for b in ("gmr", "aligned"))
        rows.append((g, a))
        print(f"{shape:12s} | |z| {g[0]:5.2f} in {g[1]:6.1%} (K {g[2]:4.1f}) | "
              f"|z| {a[0]:5.2f} in {a[1]:6.1%} (h {a[2]:4.2f} s)", flush=True)
    g = np.array([r[0] for r in rows])
    a = np.array([r[1] for r in rows])
    print(f"over {len(rows)} shapes, medians: GMR |z| {np.median(g[:, 0]):.2f}, within 3: "
          f"{np.median(g[:, 1]):.1%} (lowest {g[:, 1].min():.1%}); aligned |z| "
          f"{np.median(a[:, 0]):.2f}, within 3: {np.median(a[:, 1]):.1%} (lowest "
          f"{a[:, 1].min():.1%})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paced", action="store_true")
    parser.add_argument("--sessions", type=Path, nargs="*", default=[])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--lasa", nargs="*", default=None, metavar="SHAPE")
    args = parser.parse_args()
    if args.lasa is not None:
        lasa(args.lasa)
    if args.paced:
        paced()
    if args.sessions:
        sessions(args.sessions, args.runs)


if __name__ == "__main__":
    main()

"""Issue 18, K at the top of the range: is 1..12 too small for aligned demonstrations?

For fresh simulated sessions (``rlfd record --profile profiles/paper.yaml --task
sample_data/task_two_gaps.yaml --trials N --seed s``, the same generator as the CLI) and the
bundled sample, the default fit (DTW alignment, the ``cv`` rule) is run over K = 1..KMAX. Per
session it prints: the K the rule picks in 1..12 (today's default range) and in 1..KMAX, the
K with the best mean held-out score, the held-out mean log-likelihood per sample at K = 12
and its gain at the best K (in units of the standard error of the per-fold gain, paired),
and, for the model at each of those K, the largest distance (mm) of its mean path from the
demonstrations' mean (both on canonical time) and sigma_n at gap D. Usage (from the
repository root):

    python experiments/k_range_study.py [--kmax 24] [--sessions 5:1,5:2,5:3,8:1,8:2] [--sample]
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import numpy as np

from rlfd_cli.files.profile import load_profile
from rlfd_cli.files.session import read_session
from rlfd_cli.files.task import load_task
from rlfd_cli.model.gmm import forward_median_rule
from rlfd_cli.model.pipeline import FitOptions, fit_demonstrations
from rlfd_cli.workflow.recording import record_simulated

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "sample_data" / "task_two_gaps.yaml"


def trials_of(session: Path) -> tuple[list, list]:
    """The session's demonstrations: times (n,) s and positions (n, 2) m."""
    with read_session(session) as reader:
        trials = reader.trials("demonstrations")
    return [t.t for t in trials], [t.position for t in trials]


def sigma_n_at(schedule, point: np.ndarray) -> float:
    """sigma_n (m) where the mean path is nearest ``point``."""
    i = int(np.argmin(np.linalg.norm(schedule.mu - point, axis=1)))
    return float(schedule.sigma_n[i])


def demo_mean_distance(schedule, times, positions) -> float:
    """Largest distance (m) from each sample of mu to the nearest point of the demonstrations'
    pointwise mean after resampling every demonstration to mu's length (phase-normalised):
    a coarse space-only fidelity figure, the same for every K."""
    n = schedule.mu.shape[0]
    grid = np.linspace(0.0, 1.0, n)
    mean = np.mean([np.column_stack([np.interp(grid, np.linspace(0, 1, len(p)), p[:, d])
                                     for d in range(2)]) for p in positions], axis=0)
    d = np.min(np.linalg.norm(schedule.mu[:, None, :] - mean[None, ::20, :], axis=2), axis=1)
    return float(d.max())


def study(name: str, times, positions, kmax: int, gap_d: np.ndarray, profile: dict) -> None:
    wide = fit_demonstrations(times, positions, **profile,
                              options=FitOptions(k_range=(1, kmax)))
    sel = wide.selection
    k = sel.k_values
    scores = sel.cv_score  # (K, folds): held-out mean log-likelihood per sample
    in12 = k <= 12
    rule12 = forward_median_rule(k[in12], scores[in12])
    rule_wide = forward_median_rule(k, scores)
    best = int(k[int(np.argmax(scores.mean(axis=1)))])
    j12 = int(np.flatnonzero(k == 12)[0])
    jb = int(np.flatnonzero(k == best)[0])
    gain = scores[jb] - scores[j12]
    se = gain.std(ddof=1) / math.sqrt(gain.size) if gain.size > 1 else float("nan")
    cells = []
    for kk in sorted({rule12, rule_wide, best}):
        fit = wide if kk == wide.gmm.n_components else fit_demonstrations(
            times, positions, **profile, options=FitOptions(k=kk))
        far = demo_mean_distance(fit.schedule, times, positions)
        cells.append(f"K={kk:2d}: mu-mean {1e3 * far:4.1f} mm"
                     f" sigma_n(D) {1e3 * sigma_n_at(fit.schedule, gap_d):4.2f} mm")
    print(f"{name:16s} rule 1..12 -> {rule12:2d}, rule 1..{kmax} -> {rule_wide:2d}, best mean "
          f"{best:2d}; score K=12 {scores[j12].mean():+.3f}, gain at best {gain.mean():+.3f} "
          f"({gain.mean() / se:+.1f} SE, folds {gain.size}, folds gaining "
          f"{int((gain > 0).sum())}) | " + " | ".join(cells), flush=True)
    print(f"{'':16s} mean held-out score by K: " + " ".join(
        f"{int(a)}:{b:+.2f}" for a, b in zip(k, scores.mean(axis=1), strict=True)), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kmax", type=int, default=24)
    parser.add_argument("--sessions", default="5:1,5:2,5:3,8:1,8:2",
                        help="comma-separated TRIALS:SEED")
    parser.add_argument("--sample", action="store_true", help="the bundled sample too")
    args = parser.parse_args()
    loaded = load_profile(ROOT / "profiles" / "paper.yaml")
    task = load_task(TASK)
    p = loaded.profile
    profile = {"f_max": p.f_max, "k_max": p.k_max, "tau": p.tau}
    gap_d = np.asarray(next(g for g in task.task.gaps if g.name == "D").centre, dtype=float)
    if args.sample:
        t, x = trials_of(ROOT / "sample_data" / "session.h5")
        study("sample", t, x, args.kmax, gap_d, profile)
    with tempfile.TemporaryDirectory() as tmp:
        for spec in args.sessions.split(","):
            n, seed = (int(v) for v in spec.split(":"))
            session = Path(tmp) / f"n{n}s{seed}.h5"
            record_simulated(session, loaded, task, trials=n, seed=seed, unassisted=False,
                             argv=["experiments/k_range_study.py"])
            t, x = trials_of(session)
            study(f"{n} demos seed {seed}", t, x, args.kmax, gap_d, profile)


if __name__ == "__main__":
    main()

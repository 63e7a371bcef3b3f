"""Issue 18, "faithful in space": the default fit on paced and hesitating demonstrations.

The sets are tests/paced_demos.py's (true curve and normal spread known: paces 0.7-1.4x,
every other demonstration stops for 0.3-1.0 s, a pinch of 1.35 mm true spread). For each
shape, seed and number of demonstrations, ``fit_demonstrations`` runs as ``rlfd fit`` does
(default alignment, default K rule) over K = 1..12 (the default range) and, when that choice
is within the rule's look-ahead of the top (K >= 11: below, only the scores up to K + 2
decide, so a wider range gives the same K), over 1..KMAX; per fit: K, the largest distance
of the mean path from the true curve (target <= 2 mm) and
sigma_n where the mean passes the pinch over the true spread (target <= 1.5x). With
``--timed``, the same offsets demonstrated at one pace without hesitations, fitted over raw
time (then exactly the true progress) at the K chosen above: what the GMM itself reaches at
that K with no alignment to do, so a miss it shares is not the alignment's. The profile
is the paper's (f_max 10 N, k_max 1800 N/m, tau 0.15 s). Usage (from the repository root):

    python experiments/faithful_in_space.py [--n 5 8] [--seeds 0 1 2] [--kmax 24]
        [--shapes arc s_curve hook] [--timed]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import paced_demos  # noqa: E402
from rlfd_cli.model.gmm import K_RANGE_DEFAULT  # noqa: E402
from rlfd_cli.model.pipeline import FitOptions, fit_demonstrations  # noqa: E402

PROFILE = {"f_max": 10.0, "k_max": 1800.0, "tau": 0.15}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[5, 8])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--kmax", type=int, default=24)
    parser.add_argument("--shapes", nargs="+", choices=paced_demos.SHAPES,
                        default=list(paced_demos.SHAPES))
    parser.add_argument("--timed", action="store_true",
                        help="add the perfectly timed reference at the default range's K")
    args = parser.parse_args()
    ranges = [K_RANGE_DEFAULT, (1, args.kmax)]
    met = {r: 0 for r in ranges}
    total = 0
    for n in args.n:
        for shape in args.shapes:
            for seed in args.seeds:
                demos = paced_demos.make(n, shape=shape, seed=seed)
                cells = []
                chosen, ok, default_k = 0, False, 0
                for k_range in ranges:
                    if k_range != K_RANGE_DEFAULT and chosen < K_RANGE_DEFAULT[1] - 1:
                        met[k_range] += ok  # the same fit: the wider range cannot change K
                        cells.append(f"K 1..{args.kmax}: the same")
                        continue
                    fit = fit_demonstrations(demos.times, demos.positions, **PROFILE,
                                             options=FitOptions(k_range=k_range))
                    chosen = fit.gmm.n_components
                    if k_range == K_RANGE_DEFAULT:
                        default_k = chosen
                    dist, ratio = paced_demos.fidelity(fit.schedule, demos)
                    ok = dist <= 2e-3 and ratio <= 1.5
                    met[k_range] += ok
                    cells.append(f"K {k_range[0]}..{k_range[1]}: K={fit.gmm.n_components:2d} "
                                 f"{dist * 1e3:5.2f} mm x{ratio:4.2f} {'ok' if ok else '--'}")
                if args.timed:
                    timed = paced_demos.make(n, shape=shape, seed=seed, pace=(1.0, 1.0),
                                             hesitate_s=(0.0, 0.0))
                    k = default_k
                    fit = fit_demonstrations(timed.times, timed.positions, **PROFILE,
                                             options=FitOptions(k=k, time_alignment="raw"))
                    dist, ratio = paced_demos.fidelity(fit.schedule, timed)
                    cells.append(f"timed K={k:2d}: {dist * 1e3:5.2f} mm x{ratio:4.2f}")
                total += 1
                print(f"{shape:8s} n={n} seed={seed} | " + " | ".join(cells), flush=True)
    print(" | ".join(f"range {r[0]}..{r[1]}: both targets met on {met[r]}/{total}"
                     for r in ranges))


if __name__ == "__main__":
    main()

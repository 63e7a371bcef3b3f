"""Issue 18, "faithful in space": two changes to what the GMM is fitted on, probed (not in rlfd).

Where the default fit misses (experiments/faithful_in_space.py: the mean path 2-6 mm from
the true curve on the fast bends of the s-curve and the hook), GMR's mean is piecewise
linear in canonical time (eq. 3: each component's conditional mean is a line in t), so a
bend taken fast is cut by about its sagitta. Both variants keep the alignment, the folds
(each fold's rows built from its own warps, its pilot from its training trials only), the
held-out K rule and GMR as ``rlfd fit`` uses them, and change the rows:

* ``residual``: rows (tau, x - m(tau)), m the average of the aligned trials (their samples
  nearest to each canonical instant at the fit rate); mu(t) = m(t) + the GMR mean of the
  residual, Sigma(t) the GMR covariance. The curve is then m's, not the components' lines.
* ``residual-raw-k``: the residual rows, with K fixed at the K the default fit chooses
  on today's rows (canonical t, x), so the held-out rule decides K where it is measured
  (docs/method.md section 2) and the residual rows only change what the components fit.
* ``normal``: rows (tau, r_n, w): r_n the offset from m along m's normal, w white noise
  (0.5 mm, the same for every trial and fold), so the components fit only the normal
  spread; the timing residual along the path, which a held-out trial does not share with
  the training ones, is left out. Sigma(t) = n n^T var_n(t) + t t^T var_w.
* ``aligned``: no GMM, the reference of what the aligned trials themselves say: mu = m and
  Sigma their sample covariance (ddof 1) at each canonical instant, interpolated to 1 kHz.
* ``progress``: the GMM's input is u = T (a s + (1 - a) tau / T), s the arc length of m
  over its total; rows equally spaced in u; GMR at u(t). a = 1 is pure arc length.

Per set: K, the largest distance of the mean path from the true curve (target <= 2 mm) and
sigma_n where it passes the pinch over the true spread (target <= 1.5x), as
tests/paced_demos.py defines them. Usage (from the repository root):

    python experiments/mean_path_probe.py [--variant residual progress] [--n 5 8]
        [--seeds 0 1 2] [--alpha 0.5 1.0] [--kmax 12]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import paced_demos  # noqa: E402
from rlfd_cli.model.aligned_band import nearest_samples, sample_aligned  # noqa: E402
from rlfd_cli.model.gmm import select_k  # noqa: E402
from rlfd_cli.model.gmr import gmr  # noqa: E402
from rlfd_cli.model.pipeline import (  # noqa: E402
    FIT_RATE_HZ,
    FitOptions,
    fit_demonstrations,
    prepare_fit,
)
from rlfd_cli.model.schedule import heading, time_grid  # noqa: E402

#: The white noise of the ``normal`` variant's second column (m).
WHITE_M = 5e-4


def pilot(aligned: list[NDArray], positions: list[NDArray], t_end: float, count: int,
          use: list[int]) -> tuple[NDArray, list[NDArray], NDArray]:
    """The canonical grid g of ``count`` instants over [0, t_end], every trial's samples
    nearest to it (count, 2) and their average over the trials ``use``, m(g)."""
    g, stacked = sample_aligned(aligned, positions, t_end, count)
    xs = list(stacked)
    return g, xs, np.mean([xs[j] for j in use], axis=0)


def rows(variant: str, alpha: float, aligned: list[NDArray], positions: list[NDArray],
         t_end: float, count: int, use: list[int]) -> tuple[NDArray, NDArray, tuple]:
    """The fit rows (count per trial, 3), the trial of each, and what maps the control
    grid to the input and back to positions."""
    g, xs, m = pilot(aligned, positions, t_end, count, use)
    groups = np.repeat(np.arange(len(xs)), g.size)
    if variant.startswith("residual"):
        return np.vstack([np.column_stack([g, x - m]) for x in xs]), groups, (g, m)
    if variant == "normal":
        theta = heading(m, float(g[1] - g[0]))
        nrm = np.column_stack([-np.sin(theta), np.cos(theta)])
        noise = np.random.default_rng(0).normal(0.0, WHITE_M, (len(xs), g.size))
        return np.vstack([np.column_stack([g, np.einsum("ci,ci->c", x - m, nrm), w])
                          for x, w in zip(xs, noise, strict=True)]), groups, (g, m)
    length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(m, axis=0), axis=1))])
    u = t_end * (alpha * length / length[-1] + (1.0 - alpha) * g / t_end)
    u = np.maximum.accumulate(u + 1e-12 * np.arange(u.size))  # strictly increasing
    grid = np.linspace(u[0], u[-1], g.size)
    tau_at = np.interp(grid, u, g)  # the canonical instant of each equally spaced input
    out = [np.column_stack([grid, x[nearest_samples(tau, tau_at)]])
           for tau, x in zip(aligned, positions, strict=True)]
    return np.vstack(out), groups, (g, u)


def fit(demos: paced_demos.PacedDemos, variant: str, alpha: float, kmax: int):
    """K, mu (n, 2) m and Sigma (n, 2, 2) m^2 on the 1 kHz canonical grid."""
    prepared = prepare_fit(demos.times, demos.positions, FitOptions(k_range=(1, kmax)))
    n = len(demos.times)
    count = max(2, round(prepared.t_end * FIT_RATE_HZ) + 1)  # the fit rate, every fold too
    samples, groups, mapping = rows(variant, alpha, prepared.aligned, demos.positions,
                                    prepared.t_end, count, list(range(n)))
    folds = []
    assert prepared.alignment is not None and prepared.alignment.fold_warps is not None
    for held, warps in enumerate(prepared.alignment.fold_warps):
        fold_aligned = [w(t - t[0]) for w, t in zip(warps, demos.times, strict=True)]
        folds.append(rows(variant, alpha, fold_aligned, demos.positions,
                          float(warps[0].tau[-1]), count,
                          [j for j in range(n) if j != held])[0])
    if variant == "aligned":
        g, xs, m = pilot(prepared.aligned, demos.positions, prepared.t_end, count,
                         list(range(n)))
        d = np.stack(xs) - m  # (trials, count, 2)
        cov = np.einsum("jci,jck->cik", d, d) / (n - 1)
        t = time_grid(prepared.t_end)
        at = [np.interp(t, g, a) for a in (m[:, 0], m[:, 1], cov[:, 0, 0], cov[:, 0, 1],
                                           cov[:, 1, 1])]
        sigma = np.stack([np.stack([at[2], at[3]], -1), np.stack([at[3], at[4]], -1)], -2)
        return 0, np.column_stack(at[:2]), sigma
    candidates = list(range(1, kmax + 1))
    if variant == "residual-raw-k":  # K as the default fit chooses it on today's rows
        candidates = [fit_demonstrations(demos.times, demos.positions, f_max=10.0,
                                         k_max=1800.0, tau=0.15,
                                         options=FitOptions(k_range=(1, kmax))
                                         ).gmm.n_components]
    gmm, selection = select_k(samples, candidates, groups=groups, rule="cv",
                              rate_hz=FIT_RATE_HZ, fold_samples=folds)
    t = time_grid(prepared.t_end)
    g, second = mapping
    inputs = t if variant.startswith("residual") or variant == "normal" else np.interp(
        t, g, second)
    mu, sigma = gmr(gmm.weights, gmm.means, gmm.covariances, inputs)
    if variant == "normal":
        m = np.column_stack([np.interp(t, g, second[:, 0]), np.interp(t, g, second[:, 1])])
        theta = heading(m, 1e-3)
        nrm = np.column_stack([-np.sin(theta), np.cos(theta)])
        tan = np.column_stack([np.cos(theta), np.sin(theta)])
        mu_n = mu[:, 0]
        sigma = (sigma[:, 0, 0, None, None] * np.einsum("ni,nj->nij", nrm, nrm)
                 + WHITE_M ** 2 * np.einsum("ni,nj->nij", tan, tan))
        return selection.chosen, m + mu_n[:, None] * nrm, sigma
    if variant.startswith("residual"):
        mu = mu + np.column_stack([np.interp(t, g, second[:, 0]), np.interp(t, g, second[:, 1])])
    return selection.chosen, mu, sigma


def fidelity(mu: NDArray, sigma: NDArray, demos: paced_demos.PacedDemos) -> tuple[float, float]:
    """paced_demos.fidelity on (mu, Sigma): mm from the true curve, sigma_n at the pinch /
    its true spread (the normal of the mean path's heading, eq. 6)."""
    theta = heading(mu, 1e-3)
    normal = np.column_stack([-np.sin(theta), np.cos(theta)])
    sigma_n = np.sqrt(np.einsum("ni,nij,nj->n", normal, sigma, normal))
    near = int(np.argmin(np.linalg.norm(mu - demos.pinch, axis=1)))
    return (float(paced_demos.curve_distance(mu, demos.curve).max()) * 1e3,
            float(sigma_n[near] / demos.pinch_sd))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", nargs="+",
                        choices=("residual", "residual-raw-k", "normal", "aligned",
                                 "progress"),
                        default=["residual"])
    parser.add_argument("--n", type=int, nargs="+", default=[5, 8])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--alpha", type=float, nargs="+", default=[1.0],
                        help="progress: the weight of arc length in the input")
    parser.add_argument("--kmax", type=int, default=12)
    args = parser.parse_args()
    setups = [(v, a) for v in args.variant for a in (args.alpha if v == "progress" else [0.0])]

    def label(variant: str, alpha: float) -> str:
        return f"progress a={alpha}" if variant == "progress" else variant

    met = {s: [0, 0, 0] for s in setups}  # mean met, band met, both
    total = 0
    for n in args.n:
        for shape in paced_demos.SHAPES:
            for seed in args.seeds:
                demos = paced_demos.make(n, shape=shape, seed=seed)
                cells = []
                for variant, alpha in setups:
                    k, mu, sigma = fit(demos, variant, alpha, args.kmax)
                    dist, ratio = fidelity(mu, sigma, demos)
                    ok = (dist <= 2.0, ratio <= 1.5)
                    for i, hit in enumerate((*ok, all(ok))):
                        met[(variant, alpha)][i] += hit
                    name = label(variant, alpha)
                    cells.append(f"{name}: K={k:2d} {dist:5.2f} mm x{ratio:4.2f} "
                                 f"{'ok' if all(ok) else '--'}")
                total += 1
                print(f"{shape:8s} n={n} seed={seed} | " + " | ".join(cells), flush=True)
    for (variant, alpha), (mean, band, both) in met.items():
        name = label(variant, alpha)
        print(f"{name}: mean <= 2 mm on {mean}/{total}, band <= 1.5x on {band}/{total}, "
              f"both on {both}/{total}")


if __name__ == "__main__":
    main()

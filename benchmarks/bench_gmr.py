"""Group ``gmr``: GMR mean + full covariance for 10,000 query times, K = 7, against the
``gmr`` package, with an agreement check (and an independent 50-digit reference)."""

from __future__ import annotations

import numpy as np

import common
from common import Context, Row

NAME = "gmr"
DESCRIPTION = "rlfd gmr() on 10,000 times (K=7) vs gmr.GMM.condition().to_mvn() per time"

K = 7
N_QUERIES = 10_000
TARGET_S = 5e-3  # issue 20 item 3 (10 ms before the batched conditioning)
TOLERANCE = 1e-9


def _model():
    """K=7 GMM fitted (rlfd fit_gmm) to the demonstrations as rlfd fit samples them."""
    from rlfd_cli.model.gmm import fit_gmm
    from rlfd_cli.model.pipeline import aligned_times, fit_samples

    opts = common.fit_options()
    times, positions = common.demo_arrays()
    aligned, t_end = aligned_times(times, opts.time_alignment)
    samples = fit_samples(aligned, positions, opts.fit_rate_hz)
    return fit_gmm(samples, K, seed=opts.seed), t_end, samples.shape[0]


def _package_gmr(weights, means, covariances, t: np.ndarray):
    """The gmr package, one query time at a time: condition on t, collapse to one Gaussian."""
    from gmr import GMM

    model = GMM(n_components=weights.shape[0], priors=weights, means=means,
                covariances=covariances)
    d = means.shape[1] - 1
    mu = np.empty((t.shape[0], d))
    sigma = np.empty((t.shape[0], d, d))
    for n, tn in enumerate(t):
        mvn = model.condition([0], [tn]).to_mvn()
        mu[n] = mvn.mean
        sigma[n] = mvn.covariance
    return mu, sigma


def _reference(weights, means, covariances, t: np.ndarray, digits: int = 50):
    """Eq. 3 evaluated with mpmath at ``digits`` significant digits (float64 inputs are
    exact in mpmath), then rounded to float64: an independent check of both sides."""
    import mpmath as mp

    mp.mp.dps = digits
    k_n, dim = means.shape
    d = dim - 1
    mu_out = np.empty((t.shape[0], d))
    sigma_out = np.empty((t.shape[0], d, d))
    for n, tf in enumerate(t):
        tq = mp.mpf(float(tf))
        logs, cmeans, ccovs = [], [], []
        for i in range(k_n):
            m = [mp.mpf(float(v)) for v in means[i]]
            s = [[mp.mpf(float(v)) for v in row] for row in covariances[i]]
            var_t = s[0][0]
            logs.append(mp.log(mp.mpf(float(weights[i]))) - mp.log(2 * mp.pi * var_t) / 2
                        - (tq - m[0]) ** 2 / (2 * var_t))
            cmeans.append([m[1 + a] + s[1 + a][0] / var_t * (tq - m[0]) for a in range(d)])
            ccovs.append([[s[1 + a][1 + b] - s[1 + a][0] * s[0][1 + b] / var_t
                           for b in range(d)] for a in range(d)])
        top = max(logs)
        p = [mp.exp(v - top) for v in logs]
        total = mp.fsum(p)
        h = [v / total for v in p]
        mean = [mp.fsum(h[i] * cmeans[i][a] for i in range(k_n)) for a in range(d)]
        for a in range(d):
            mu_out[n, a] = float(mean[a])
            for b in range(d):
                sigma_out[n, a, b] = float(mp.fsum(
                    h[i] * (ccovs[i][a][b] + (cmeans[i][a] - mean[a]) * (cmeans[i][b] - mean[b]))
                    for i in range(k_n)))
    return mu_out, sigma_out


def run(ctx: Context) -> list[Row]:
    from rlfd_cli.model.gmr import gmr

    gmm, t_end, n_fit = _model()
    w, m, c = gmm.weights, gmm.means, gmm.covariances
    t = np.linspace(0.0, t_end, N_QUERIES)
    rows = []

    samples = common.time_calls(lambda: gmr(w, m, c, t), ctx.repeats(50, 3), warmup=1)
    med = common.median(samples)
    mu, sigma = gmr(w, m, c, t)
    rows.append(Row(
        name="gmr.rlfd",
        measured=common.fmt_median_min(samples),
        target=f"<= {TARGET_S * 1e3:g} ms",
        status=common.verdict(med, TARGET_S),
        notes=common.join_notes(
            f"{N_QUERIES} times over 0..{t_end:.2f} s, K={K} (fit_gmm on {n_fit} fit samples),"
            " mean (n,2) + covariance (n,2,2)",
            common.min_disagrees(samples, TARGET_S)),
        value=med, unit="s", samples=samples,
    ))

    # The gmr package is ~1000x slower: in quick mode only every 500th query, extrapolated.
    stride = 500 if ctx.quick else 1
    tq = t[::stride]
    pkg_out: list[tuple[np.ndarray, np.ndarray]] = []
    pkg_samples = common.time_calls(lambda: pkg_out.append(_package_gmr(w, m, c, tq)),
                                    ctx.repeats(3, 1), warmup=0)
    pkg_med = common.median(pkg_samples) * stride
    pkg_mu, pkg_sigma = pkg_out[-1]
    scaled = [s * stride for s in pkg_samples]
    rows.append(Row(
        name="gmr.package",
        measured=common.fmt_median_min(scaled),
        target="reference (~7.5 s)",
        status="INFO",
        notes=common.join_notes(
            "gmr.GMM.condition([0],[t]).to_mvn() per time",
            f"{pkg_med / med:.0f}x rlfd's median (same run)",
            f"quick: {tq.shape[0]} queries timed, x{stride} extrapolated" if stride > 1 else ""),
        value=pkg_med, unit="s", samples=scaled,
        extra={"queries_timed": int(tq.shape[0])},
    ))

    # Agreement, and which side is nearer an independent 50-digit evaluation of eq. 3.
    d_mu = np.abs(mu[::stride] - pkg_mu)
    d_sigma = np.abs(sigma[::stride] - pkg_sigma)
    worst = max(float(d_mu.max()), float(d_sigma.max()))
    picks = np.unique(np.concatenate([
        np.argsort(d_mu.max(axis=1))[-5:], np.argsort(d_sigma.reshape(len(tq), -1).max(axis=1))
        [-5:], np.linspace(0, len(tq) - 1, 10).astype(int)]))
    ref_mu, ref_sigma = _reference(w, m, c, tq[picks])
    err = {
        "rlfd_mean": float(np.abs(mu[::stride][picks] - ref_mu).max()),
        "rlfd_cov": float(np.abs(sigma[::stride][picks] - ref_sigma).max()),
        "gmr_mean": float(np.abs(pkg_mu[picks] - ref_mu).max()),
        "gmr_cov": float(np.abs(pkg_sigma[picks] - ref_sigma).max()),
    }
    sigma_scale = float(np.abs(sigma).max())
    rows.append(Row(
        name="gmr.agreement",
        measured=f"mean {d_mu.max():.1e} m, cov {d_sigma.max():.1e} m^2",
        target=f"max abs diff <= {TOLERANCE:g}",
        status=common.verdict(worst, TOLERANCE),
        notes=common.join_notes(
            f"over {len(tq)} times; vs 50-digit mpmath on {len(picks)} times (incl. the worst):"
            f" rlfd mean {err['rlfd_mean']:.1e} cov {err['rlfd_cov']:.1e}, gmr mean "
            f"{err['gmr_mean']:.1e} cov {err['gmr_cov']:.1e}",
            f"largest |cov| entry {sigma_scale:.1e} m^2"),
        value=worst, unit="abs diff",
        extra={"max_abs_diff_mean": float(d_mu.max()), "max_abs_diff_cov": float(d_sigma.max()),
               "reference_errors": err, "reference_times": tq[picks].tolist()},
    ))
    return rows

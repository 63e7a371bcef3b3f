"""Group ``fit``: the ``rlfd fit`` numerics, a plain scikit-learn BIC sweep, the whole CLI."""

from __future__ import annotations

import os
import shutil
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import common
from common import Context, Row

NAME = "fit"
DESCRIPTION = ("fit_demonstrations (time alignment, EM with several starts, K by held-out "
               "demonstrations) side by side with the raw-time fit; a plain sklearn BIC "
               "sweep; rlfd fit CLI")

TARGET_FIT_S = 1.0  # alignment, fitting and K selection, 5 x 10 s at 1 kHz (issue 18)
TARGET_RAW_FIT_S = 0.6  # the raw-time fit and K selection (issue 8)
TARGET_CLI_S = 2.5  # the whole `rlfd fit` process
TARGET_RATIO = 5.0  # the plain sklearn sweep / the pipeline, in the same run
SWEEP_K = range(1, 11)


def _full_rate_samples() -> np.ndarray:
    """All samples (t, x1, x2) of the 5 demonstrations at 1 kHz, time from each start."""
    times, positions = common.demo_arrays()
    return np.vstack([np.column_stack([t - t[0], x]) for t, x in zip(times, positions,
                                                                     strict=True)])


def _sklearn_sweep(X: np.ndarray) -> tuple[list[float], int]:
    from sklearn.mixture import GaussianMixture

    bic = []
    n_warnings = 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for k in SWEEP_K:
            model = GaussianMixture(n_components=k, covariance_type="full", random_state=0)
            model.fit(X)
            bic.append(float(model.bic(X)))
        n_warnings = len(caught)
    return bic, n_warnings


def _cpu() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _raw_fit():
    from rlfd_cli.model.pipeline import FitOptions, fit_demonstrations

    times, positions = common.demo_arrays()
    p = common.profile()
    return fit_demonstrations(times, positions, f_max=p.f_max, k_max=p.k_max, tau=p.tau,
                              options=FitOptions(time_alignment="raw"))


def _fit_every_exponential():
    """The aligned fit with the E-step exponentiating every argument, underflowing ones
    included (the E-step before it skipped them): the same fit, bit for bit."""
    from rlfd_cli.model import em

    kept = em.UNDERFLOW
    em.UNDERFLOW = -np.inf
    try:
        return common.fit()
    finally:
        em.UNDERFLOW = kept


def _align_only():
    from rlfd_cli.model.alignment import align

    times, positions = common.demo_arrays()
    return align(times, positions)


def run(ctx: Context) -> list[Row]:
    import sklearn.mixture  # noqa: F401  (warm-up import, not timed)
    import threadpoolctl

    common.demonstrations()  # simulate the demonstrations before any timing
    rows = []

    # 1a. The pipeline numerics in-process.
    start = time.perf_counter()
    result = common.fit()
    first_call = time.perf_counter() - start
    cpu0 = os.times()
    samples = common.time_calls(common.fit, ctx.repeats(7, 2), warmup=0)
    cpu1 = os.times()
    cpu_per_fit = ((cpu1.user + cpu1.system + cpu1.children_user + cpu1.children_system)
                   - (cpu0.user + cpu0.system + cpu0.children_user + cpu0.children_system)
                   ) / len(samples)
    med = common.median(samples)
    sel = result.selection
    rows.append(Row(
        name="fit.pipeline",
        measured=common.fmt_median_min(samples),
        target=f"<= {TARGET_FIT_S} s of CPU (issue 18: compute)",
        status=common.verdict(cpu_per_fit, TARGET_FIT_S),
        notes=common.join_notes(
            f"{result.n_samples} samples -> {result.n_fit_samples} at "
            f"{common.fit_options().fit_rate_hz:g} Hz, K={sel.k_values[0]}..{sel.k_values[-1]},"
            f" chose K={sel.chosen} ({sel.rule_name})",
            f"CPU {common.fmt_time(cpu_per_fit)} per fit (both processes; the verdict)",
            f"first call {common.fmt_time(first_call)}",
            common.min_disagrees(samples, TARGET_FIT_S)),
        value=med, unit="s", samples=samples,
        extra={"k_values": sel.k_values.tolist(), "bic": sel.bic.tolist(), "chosen": sel.chosen,
               "cpu_s_per_fit": cpu_per_fit,
               "cv_mean": None if sel.cv_mean is None else sel.cv_mean.tolist()},
    ))
    if ctx.explain(common.verdict(med, TARGET_FIT_S)):
        ctx.detail("fit.pipeline profile (cProfile, by tottime)", common.profile_call(common.fit))

    # 1a'. Side by side: the same fit over raw time, and the alignment alone (CPU per call).
    for name, call, target in (("fit.pipeline_raw_time", _raw_fit, TARGET_RAW_FIT_S),
                               ("fit.pipeline_every_exp", _fit_every_exponential, None),
                               ("fit.alignment_only", _align_only, None)):
        cpu0 = _cpu()
        timed = common.time_calls(call, ctx.repeats(5, 2), warmup=0)
        cpu = (_cpu() - cpu0) / len(timed)
        m = common.median(timed)
        raw_result = call()
        if name.endswith("every_exp"):
            same = all(np.array_equal(getattr(raw_result.schedule, a), getattr(result.schedule, a))
                       for a in ("mu", "theta", "k_t", "k_n"))
            about = (f"the E-step exponentiating underflowing arguments too (as before); "
                     f"schedule {'bit for bit the same' if same else 'DIFFERS'}")
        elif name.endswith("raw_time"):
            about = f"chose K={raw_result.selection.chosen}"
        else:
            about = f"{raw_result.iterations} DBA iterations, T_c {raw_result.t_canonical:.2f} s"
        rows.append(Row(
            name=name,
            measured=common.fmt_median_min(timed),
            target=f"<= {target} s" if target else "reference",
            status=common.verdict(m, target) if target else "INFO",
            notes=common.join_notes(
                f"CPU {common.fmt_time(cpu)} per call (both processes); aligned fit CPU "
                f"{common.fmt_time(cpu_per_fit)}", about),
            value=m, unit="s", samples=timed, extra={"cpu_s_per_call": cpu},
        ))

    # 1b. Plain scikit-learn sweep over the full-rate data (default threads, no standardising).
    X = _full_rate_samples()
    blas_threads = sorted({p["num_threads"] for p in threadpoolctl.threadpool_info()
                           if p["user_api"] == "blas"})
    bics: list[list[float]] = []
    n_warn = [0]

    def sweep() -> None:
        bic, count = _sklearn_sweep(X)
        bics.append(bic)
        n_warn[0] += count

    sweep_samples = common.time_calls(sweep, ctx.repeats(3, 1), warmup=0)
    sweep_med = common.median(sweep_samples)
    bic = np.array(bics[-1])
    argmin_k = int(list(SWEEP_K)[int(np.argmin(bic))])
    rows.append(Row(
        name="fit.sklearn_sweep_1kHz",
        measured=common.fmt_median_min(sweep_samples),
        target=f">= {TARGET_RATIO:g}x the pipeline (same run)",
        status="PASS" if sweep_med >= TARGET_RATIO * med else "FAIL",
        notes=common.join_notes(
            f"GaussianMixture K=1..10 fit+bic on all {X.shape[0]} samples; "
            f"{sweep_med / med:.1f}x the pipeline's median (same run)",
            f"argmin BIC K={argmin_k}",
            f"BLAS threads {blas_threads}",
            f"{n_warn[0]} warnings" if n_warn[0] else ""),
        value=sweep_med, unit="s", samples=sweep_samples,
        extra={"bic": bic.tolist(), "n_samples": int(X.shape[0]),
               "ratio_to_pipeline": sweep_med / med},
    ))

    # 1b'. The same sweep with BLAS limited to one thread (as rlfd's fit runs EM): separates
    # the data-size cost from BLAS threads spinning against other load. Full mode only.
    if not ctx.quick:
        with threadpoolctl.threadpool_limits(limits=1, user_api="blas"):
            one_samples = common.time_calls(lambda: _sklearn_sweep(X), 3, warmup=0)
        one_med = common.median(one_samples)
        rows.append(Row(
            name="fit.sklearn_sweep_1kHz_1thread",
            measured=common.fmt_median_min(one_samples),
            target="reference",
            status="INFO",
            notes=common.join_notes(
                "the same sweep under threadpool_limits(1, 'blas')",
                f"{one_med / med:.1f}x the pipeline's median, {sweep_med / one_med:.2f}x "
                "faster than default threads" if one_med < sweep_med else
                f"{one_med / med:.1f}x the pipeline's median, {one_med / sweep_med:.2f}x "
                "slower than default threads"),
            value=one_med, unit="s", samples=one_samples,
        ))

    # 1c. The whole CLI: rlfd record once, then rlfd fit on a fresh copy each time.
    with tempfile.TemporaryDirectory(prefix="rlfd-bench-") as tmp:
        recorded = Path(tmp) / "recorded.h5"
        work = Path(tmp) / "S.h5"
        start = time.perf_counter()
        common.run_command(common.command_argv(
            "record", str(recorded), "--profile", str(common.PROFILE_FILE),
            "--task", str(common.TASK_FILE), "--trials", str(common.N_DEMOS)))
        record_s = time.perf_counter() - start

        def fresh_copy() -> None:
            shutil.copyfile(recorded, work)

        cli_samples = common.time_command(common.command_argv("fit", str(work)),
                                          ctx.repeats(5, 2), warmup=1, before=fresh_copy)
        fresh_copy()
        imports = common.import_times("fit", str(work))
    cli_med = common.median(cli_samples)
    top = ", ".join(f"{name} {common.fmt_time(sec)}"
                    for name, sec in list(imports.by_package().items())[:4])
    rows.append(Row(
        name="fit.cli",
        measured=common.fmt_median_min(cli_samples),
        target=f"<= {TARGET_CLI_S} s",
        status=common.verdict(cli_med, TARGET_CLI_S),
        notes=common.join_notes(
            "subprocess `rlfd fit S` on a 5-trial `rlfd record` session (fresh copy each run)",
            f"{cli_med - med:+.2f} s over the in-process fit; imports "
            f"{common.fmt_time(imports.total_s)} (-X importtime, one run: {top})",
            f"`rlfd record --trials 5` took {common.fmt_time(record_s)}"),
        value=cli_med, unit="s", samples=cli_samples,
        extra={"record_s": record_s, "import_s": imports.total_s,
               "imports_by_package_s": imports.by_package()},
    ))
    return rows

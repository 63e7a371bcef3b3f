"""From stored demonstrations to a fitted model and schedule (paper sections II-III.A).

Orchestrates the pure numerics: time alignment (by default DTW barycentre averaging,
:mod:`rlfd_cli.model.alignment`), decimation for the fit, GMM with K selection (eq. 2), GMR
on the 1 kHz control grid (eq. 3) and the TNVIC schedule (eqs 6-11).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from rlfd_cli import bounds
from rlfd_cli.bounds import BandMethod, EndsMethod, TimeAlignment
from rlfd_cli.errors import InputError
from rlfd_cli.model.aligned_band import (
    BandChoice,
    band_on_grid,
    choose_width,
    moments,
    sample_aligned,
)
from rlfd_cli.model.alignment import Alignment, align
from rlfd_cli.model.gmm import (
    K_RANGE_DEFAULT,
    K_RULE_DEFAULT,
    GaussianMixture,
    KSelection,
    select_k,
)
from rlfd_cli.model.schedule import (
    CONTROL_PERIOD,
    EndAnchor,
    Schedule,
    build_schedule,
    schedule_of,
    time_grid,
)

#: Samples per second used to fit the GMM. Demonstrated movements have no content above a few
#: Hz, so 25 Hz keeps their shape while the fit stays fast (50 000 samples -> 1 250).
FIT_RATE_HZ = 25.0

#: "dtw": each trial warped onto a canonical time (DBA with a slope-constrained DTW; the
#: default); "raw": time since each trial's start (the paper); "normalised": every trial
#: rescaled to the mean duration (names: :class:`rlfd_cli.bounds.TimeAlignment`).
TIME_ALIGNMENTS: tuple[str, ...] = tuple(name.value for name in TimeAlignment)
TIME_ALIGNMENT_DEFAULT: str = TimeAlignment.DTW.value

#: How the mean path is made to start and end where the demonstrations do (docs/method.md):
#: "pad" fits the demonstrated rest before the start and after the end as well; "blend"
#: bends the GMR mean into the demonstrations' mean start and end; "none" is the plain GMR
#: (names: :class:`rlfd_cli.bounds.EndsMethod`).
ENDS_METHODS: tuple[str, ...] = tuple(name.value for name in EndsMethod)
ENDS_DEFAULT: str = EndsMethod.BLEND.value
#: Where the schedule's mean and band come from (names: :class:`rlfd_cli.bounds.BandMethod`):
#: GMR of the GMM (eq. 3), or the aligned demonstrations (:mod:`rlfd_cli.model.aligned_band`).
#: Unless asked for (``FitOptions.band``), the aligned demonstrations' wherever they can give
#: it (:func:`band_method`), GMR's otherwise; docs/method.md section 3b says why.
BAND_DEFAULT: str = BandMethod.ALIGNED.value
#: The aligned band needs this many demonstrations: its width is chosen on held-out ones,
#: and each fold's band is the spread of the others (two or more).
BAND_ALIGNED_MIN_TRIALS = 3

#: Rest (s) added before each trial's start and after the last trial's end by "pad".
PAD_S = 0.5
#: A trial is at rest at an end when it moves at most REST_SPEED over REST_WINDOW there.
REST_SPEED = 0.005  # m/s
REST_WINDOW = 0.05  # s
#: "blend": the mean path is bent into the demonstrated ends over this time at each end (s).
BLEND_S = 0.5

#: Fewer fit samples per component than this cannot support a full 3-D Gaussian (10 numbers).
SAMPLES_PER_COMPONENT = 10


class TooFewSamplesError(ValueError):
    """The demonstrations are too short for the requested number of components."""


@dataclass(frozen=True)
class FitOptions:
    """How ``rlfd fit`` fits: K fixed (``k``) or chosen over ``k_range`` by ``k_rule``
    (``cv``: held-out demonstrations; ``bic``: the paper's BIC argmin)."""

    k: int | None = None
    k_range: tuple[int, int] = K_RANGE_DEFAULT
    k_rule: str = K_RULE_DEFAULT
    seed: int = 0
    fit_rate_hz: float = FIT_RATE_HZ
    time_alignment: str = TIME_ALIGNMENT_DEFAULT
    ends: str = ENDS_DEFAULT
    #: None: the default (:func:`band_method`); "gmr" or "aligned" when asked for.
    band: str | None = None

    def __post_init__(self) -> None:
        """``rlfd fit``'s bounds and choices (:mod:`rlfd_cli.bounds`), for library callers
        too: a value the CLI refuses is an InputError (exit 2) here, in the same words."""
        bounds.check("fit", {"--k": self.k, "--seed": self.seed,
                             "--fit-rate": self.fit_rate_hz})
        for flag, field in (("--k-rule", "k_rule"), ("--time-alignment", "time_alignment"),
                            ("--ends", "ends"), ("--band", "band")):
            if field == "band" and self.band is None:  # the default, which depends on
                continue  # the demonstrations (band_method)
            # a plain str from here on (bounds.choose)
            object.__setattr__(self, field, bounds.choose("fit", flag, getattr(self, field)))
        lo, hi = self.k_range
        if not (isinstance(lo, int) and isinstance(hi, int) and 1 <= lo <= hi <= bounds.K_MAX):
            raise InputError(f"--k-range: {lo}:{hi} must satisfy 1 <= LO <= HI <= {bounds.K_MAX}")

    def as_attrs(self) -> dict[str, object]:
        """The options as /model/gmm stores them, without ``band``: what is stored is the
        band the fit used (:attr:`FitResult.band_method`)."""
        out = asdict(self)
        del out["band"]
        out["k"] = -1 if self.k is None else self.k  # HDF5 attrs cannot hold None
        out["k_range"] = list(self.k_range)
        # /model/gmm's k_rule is the rule in words; the option asked for is stored beside it.
        out["k_rule_requested"] = out.pop("k_rule")
        return out


@dataclass(frozen=True)
class FitResult:
    """The fitted GMM, its K selection, the schedule and what went into them."""

    gmm: GaussianMixture
    selection: KSelection
    schedule: Schedule
    t_end: float
    n_samples: int
    n_fit_samples: int
    ends: dict[str, object]
    alignment: Alignment | None = None
    #: With the aligned band: the kernel width chosen and its held-out scores.
    band: BandChoice | None = None

    @property
    def band_method(self) -> str:
        """Where the schedule's mean and band came from: "aligned" or "gmr"."""
        return BandMethod.GMR.value if self.band is None else BandMethod.ALIGNED.value


def band_method(asked: str | None, n_trials: int, time_alignment: str = "dtw") -> str:
    """The band a fit uses: the one asked for, else the aligned demonstrations' from
    :data:`BAND_ALIGNED_MIN_TRIALS` demonstrations on, when they are aligned in time (dtw or
    normalised), and GMR's otherwise (on raw time a shorter demonstration has no samples at
    the end of the others, and the paper's setting is GMR's)."""
    if asked is not None:
        return asked
    if n_trials < BAND_ALIGNED_MIN_TRIALS or time_alignment == TimeAlignment.RAW.value:
        return BandMethod.GMR.value
    return BAND_DEFAULT


def aligned_times(times: list[NDArray[np.float64]], alignment: str):
    """Per-trial time from its first sample (s); "normalised" rescales every trial to the
    mean duration (removes speed differences between trials; the paper uses "raw")."""
    shifted = [t - t[0] for t in times]
    if alignment == "raw":
        return shifted, float(max(t[-1] for t in shifted))
    mean_duration = float(np.mean([t[-1] for t in shifted]))
    return [t * (mean_duration / t[-1]) for t in shifted], mean_duration


def fit_samples(times: list[NDArray], positions: list[NDArray], rate_hz: float) -> NDArray:
    """Stack (t, x1, x2) rows of all trials, each decimated to about ``rate_hz``."""
    return fit_samples_grouped(times, positions, rate_hz)[0]


def fit_samples_grouped(times: list[NDArray], positions: list[NDArray],
                        rate_hz: float, recorded: list[NDArray] | None = None,
                        ) -> tuple[NDArray, NDArray[np.int64]]:
    """:func:`fit_samples` and the index of the trial of each row (N,). ``recorded``: the
    trials' recorded times, whose sampling rate sets the decimation (default ``times``;
    warped times are not equally spaced)."""
    rows, groups = [], []
    for j, (t, x) in enumerate(zip(times, positions, strict=True)):
        clock = t if recorded is None else recorded[j]
        native = 1.0 / float(np.median(np.diff(clock)))
        step = max(1, round(native / rate_hz))
        rows.append(np.column_stack([t[::step], x[::step]]))
        groups.append(np.full(rows[-1].shape[0], j, dtype=np.int64))
    return np.vstack(rows), np.concatenate(groups)


def at_rest(t: NDArray, x: NDArray, at_end: bool = False) -> bool:
    """Whether a trial (t (n,) s, x (n, 2) m) moves at most REST_SPEED over its first (or
    last) REST_WINDOW s: the largest distance from the end sample within the window, over the
    window, in m/s."""
    window = (t <= t[0] + REST_WINDOW) if not at_end else (t >= t[-1] - REST_WINDOW)
    ref = x[-1] if at_end else x[0]
    return bool(np.linalg.norm(x[window] - ref, axis=1).max() <= REST_SPEED * REST_WINDOW)


def end_statistics(times: list[NDArray], positions: list[NDArray]) -> dict[str, object]:
    """The demonstrations' mean start and end (m) and whether they all rest there."""
    return {
        "start_mean_m": np.mean([x[0] for x in positions], axis=0),
        "end_mean_m": np.mean([x[-1] for x in positions], axis=0),
        "start_at_rest": all(at_rest(t, x) for t, x in zip(times, positions, strict=True)),
        "end_at_rest": all(at_rest(t, x, True) for t, x in zip(times, positions, strict=True)),
    }


def rest_padding(times: list[NDArray], positions: list[NDArray], t_end: float,
                 rate_hz: float, pad_s: float = PAD_S, *, start: bool = True,
                 end: bool = True) -> tuple[NDArray, NDArray[np.int64]]:
    """Rows (t, x1, x2) continuing each trial's rest at ``rate_hz``: its first position over
    [-pad_s, 0) and its last position from its end to t_end + pad_s. With the demonstrated rest
    on both sides of t = 0 and t_end, GMR is interpolating there, not extrapolating a
    component's slope. Returns rows (M, 3) and the trial index of each (M,)."""
    rows, groups = [], []
    step = 1.0 / rate_hz
    for j, (t, x) in enumerate(zip(times, positions, strict=True)):
        parts = []
        if start:
            before = -step * np.arange(1, round(pad_s * rate_hz) + 1)[::-1]
            parts.append(np.column_stack([before, np.tile(x[0], (before.size, 1))]))
        if end:
            after = np.arange(t[-1] + step, t_end + pad_s + step / 2, step)
            parts.append(np.column_stack([after, np.tile(x[-1], (after.size, 1))]))
        for part in parts:
            rows.append(part)
            groups.append(np.full(part.shape[0], j, dtype=np.int64))
    if not rows:
        return np.empty((0, 3)), np.empty(0, dtype=np.int64)
    return np.vstack(rows), np.concatenate(groups)


@dataclass(frozen=True)
class FitSamples:
    """What both fits (plain and task-parameterised) learn from: the aligned trials, their
    decimated (t, x1, x2) rows (N, 3) with the trial of each (N,) and whether it is scored
    (False: rest padding), the end statistics, t_end (s) and the candidate K that the
    samples support."""

    aligned: list[NDArray[np.float64]]
    samples: NDArray[np.float64]
    groups: NDArray[np.int64]
    scored: NDArray[np.bool_]
    ends: dict[str, object]
    t_end: float
    k_values: list[int]
    alignment: Alignment | None = None
    #: With "dtw": for the fold of each trial, the rows of ``samples`` with the times as
    #: aligned without that trial (its own aligned to the fold's template only).
    fold_samples: list[NDArray[np.float64]] | None = None


def _rows(aligned: list[NDArray], times: list[NDArray], positions: list[NDArray],
          t_end: float, options: FitOptions, ends: dict[str, object],
          ) -> tuple[NDArray, NDArray[np.int64], NDArray[np.bool_]]:
    """The fit rows (t, x1, x2) of aligned trials, their trial and whether scored."""
    samples, groups = fit_samples_grouped(aligned, positions, options.fit_rate_hz, times)
    scored = np.ones(samples.shape[0], dtype=bool)
    if options.ends == "pad" and (ends["start_at_rest"] or ends["end_at_rest"]):
        pad, pad_groups = rest_padding(aligned, positions, t_end, options.fit_rate_hz,
                                       start=bool(ends["start_at_rest"]),
                                       end=bool(ends["end_at_rest"]))
        samples = np.vstack([samples, pad])
        groups = np.concatenate([groups, pad_groups])
        scored = np.concatenate([scored, np.zeros(pad.shape[0], dtype=bool)])
    return samples, groups, scored


def prepare_fit(times: list[NDArray[np.float64]], positions: list[NDArray[np.float64]],
                options: FitOptions, *, align_on: list[NDArray[np.float64]] | None = None,
                ) -> FitSamples:
    """Time alignment, decimation to ``options.fit_rate_hz``, rest padding for ``ends="pad"``
    and the candidate K (fixed, or ``k_range`` cut to what the samples support). With "dtw"
    also the samples of every held-out fold as aligned without its trial; ``align_on``: what
    the DTW compares, per trial (n_j, D) at the times of ``times`` (default the positions;
    :func:`rlfd_cli.model.tpgmm.prepare_tp_fit` gives frame features for several layouts).
    Raises :class:`TooFewSamplesError` when they support none."""
    alignment = fold_samples = None
    if options.time_alignment == "dtw":
        alignment = align(times, positions if align_on is None else align_on,
                          folds=len(times) >= 2)
        aligned = [w(t - t[0]) for w, t in zip(alignment.warps, times, strict=True)]
        t_end = alignment.t_canonical
    else:
        aligned, t_end = aligned_times(times, options.time_alignment)
    ends = end_statistics(aligned, positions)
    samples, groups, scored = _rows(aligned, times, positions, t_end, options, ends)
    if alignment is not None and alignment.fold_warps is not None:
        fold_samples = []
        for warps in alignment.fold_warps:
            fold_aligned = [w(t - t[0]) for w, t in zip(warps, times, strict=True)]
            rows, _, _ = _rows(fold_aligned, times, positions, float(warps[0].tau[-1]),
                               options, ends)
            if rows.shape != samples.shape:  # same trials, rates and ends: same rows
                raise AssertionError("fold samples do not match the fit samples")
            fold_samples.append(rows)
    lo, hi = options.k_range
    candidates = [options.k] if options.k is not None else list(range(lo, hi + 1))
    supported = samples.shape[0] // SAMPLES_PER_COMPONENT
    if min(candidates) > supported:
        raise TooFewSamplesError(
            f"{samples.shape[0]} fit samples support at most K = {supported} "
            f"({SAMPLES_PER_COMPONENT} per component); record longer or more trials, "
            "raise --fit-rate, or lower --k / --k-range")
    return FitSamples(aligned, samples, groups, scored, ends, t_end,
                      sorted({int(k) for k in candidates if k <= supported}), alignment,
                      fold_samples)


def fit_demonstrations(
    times: list[NDArray[np.float64]],
    positions: list[NDArray[np.float64]],
    *,
    f_max: float,
    k_max: float,
    tau: float,
    options: FitOptions,
    dt: float = CONTROL_PERIOD,
) -> FitResult:
    """Fit the GMM (K by the rule unless fixed) and build the 1 kHz schedule up to the last
    demonstrated time. times: list of (N_j,) s; positions: list of (N_j, 2) m."""
    prepared = prepare_fit(times, positions, options)
    samples, groups, scored = prepared.samples, prepared.groups, prepared.scored
    ends, t_end, candidates = prepared.ends, prepared.t_end, prepared.k_values
    gmm, selection = select_k(samples, candidates, groups=groups, scored=scored,
                              rule=options.k_rule, seed=options.seed,
                              rate_hz=options.fit_rate_hz, fixed=options.k,
                              fold_samples=prepared.fold_samples)
    anchor = None
    if options.ends == "blend":
        anchor = EndAnchor(np.asarray(ends["start_mean_m"]), np.asarray(ends["end_mean_m"]),
                           BLEND_S, bool(ends["start_at_rest"]), bool(ends["end_at_rest"]))
    choice = None
    if band_method(options.band, len(times), options.time_alignment) == \
            BandMethod.ALIGNED.value:
        t = time_grid(t_end, dt)
        mu, sigma, choice = band_of_aligned(prepared, times, positions, options, t)
        schedule = schedule_of(t, mu, sigma, f_max=f_max, k_max=k_max, tau=tau, dt=dt,
                               anchor=anchor)
    else:
        schedule = build_schedule(gmm, t_end=t_end, f_max=f_max, k_max=k_max, tau=tau,
                                  dt=dt, anchor=anchor)
    return FitResult(gmm, selection, schedule, t_end, int(sum(len(t) for t in times)),
                     int(scored.sum()), ends, prepared.alignment, choice)


def band_of_aligned(prepared: FitSamples, times: list[NDArray[np.float64]],
                    positions: list[NDArray[np.float64]], options: FitOptions,
                    t: NDArray[np.float64],
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], BandChoice]:
    """mu (n, 2) m and sigma (n, 2, 2) m^2 on the control grid t from the aligned trials
    (:mod:`rlfd_cli.model.aligned_band`), sampled at the fit rate; the kernel width is
    chosen on held-out trials, each fold aligned without its trial (with "dtw"; the other
    alignments do not depend on the trials left out)."""
    if len(times) < BAND_ALIGNED_MIN_TRIALS:
        raise InputError(f"--band aligned needs at least {BAND_ALIGNED_MIN_TRIALS} "
                         "demonstrations (the band is their own spread, and its width is "
                         "chosen on held-out ones); without --band, fewer get GMR's band")
    count = max(2, round(prepared.t_end * options.fit_rate_hz) + 1)
    g, x = sample_aligned(prepared.aligned, positions, prepared.t_end, count)
    step = float(g[1] - g[0])
    warps = prepared.alignment.fold_warps if prepared.alignment is not None else None
    if warps is not None:
        folds = [sample_aligned([w(tj - tj[0]) for w, tj in zip(fold, times, strict=True)],
                                positions, float(fold[0].tau[-1]), count)[1]
                 for fold in warps]
    else:
        folds = [x] * len(times)
    choice = choose_width(folds, step)
    m, cov = moments(x, step, choice.h_s)
    mu, sigma = band_on_grid(g, m, cov, t)
    return mu, sigma, choice

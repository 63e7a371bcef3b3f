"""The default K rule (held-out demonstrations) on demonstration sets generated here
(tests/model_data.py: several shapes, 2-20 demonstrations, 20 Hz-1 kHz, different spreads):
not the top of the range unless more components keep predicting better, the same K whatever
the range around it, stable across EM seeds and fit rates; the held-out coverage; and mean
paths that start and end where the demonstrations do."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from model_data import SETS, DemoSet, arrays
from rlfd_cli.model.gmm import EM_TOL, forward_median_rule
from rlfd_cli.model.pipeline import FitOptions, fit_demonstrations

pytestmark = pytest.mark.slow

PROFILE = {"f_max": 10.0, "k_max": 1800.0, "tau": 0.15}


@cache
def fit(name: str, k_range=(1, 12), seed: int = 0, rate: float = 25.0, ends: str = "blend"):
    t, x = arrays(SETS[name].demos())
    return fit_demonstrations(t, x, **PROFILE, options=FitOptions(
        k_range=k_range, seed=seed, fit_rate_hz=rate, ends=ends))


@pytest.mark.parametrize("name", sorted(SETS))
def test_k_is_inside_the_range_or_the_scores_keep_rising(name):
    sel = fit(name).selection
    assert sel.rule_name == "cv"
    if sel.top_of_range:
        # Only when the last steps up to the top were real gains for the typical fold: the
        # median of the per-fold gains beyond the standard error of that median ...
        # (with fewer than 5 folds: the mean gain beyond its standard error)
        def beats(upper: int, j: int) -> bool:
            gain = sel.cv_score[upper] - sel.cv_score[j]
            if gain.size < 5:
                return bool(gain.mean() > gain.std(ddof=1) / np.sqrt(gain.size))
            median = np.median(gain)
            mad = np.median(np.abs(gain - median))
            return bool(median > 1.2533 * 1.4826 * mad / np.sqrt(gain.size))

        assert beats(-1, -2) and (beats(-2, -3) or beats(-1, -3))
        # ... and the warning says so exactly when a wider range goes on past the top (the
        # rule fits K = 13, 14 to test it; the fits up to 14 are the same in both runs).
        warned = any("top of the candidate range" in w for w in sel.warnings)
        assert warned == (fit(name, (1, 20)).selection.chosen > sel.chosen), sel.warnings
        assert warned or "neither beats K = 12" in sel.rule
    else:
        assert sel.chosen < sel.k_values[-1]
        assert not any("top of the candidate range" in w for w in sel.warnings)


@pytest.mark.parametrize("name", sorted(SETS))
def test_same_k_for_ranges_1_12_2_12_3_12_and_1_20(name):
    base = fit(name).selection
    wide = fit(name, (1, 20)).selection
    if base.top_of_range:  # 1:12 ran out of candidates; 1:20 may go on, never below
        assert wide.chosen >= base.chosen
        return
    assert wide.chosen == base.chosen
    # The K <= 12 fits are the same in both runs, so lower bottoms follow from the table;
    # the run with bottom 3 is a separate fit.
    for lo in (2, 3):
        if base.chosen >= lo:
            j = lo - 1
            assert forward_median_rule(base.k_values[j:], base.cv_score[j:]) == base.chosen
    if base.chosen >= 3:
        assert fit(name, (3, 12)).selection.chosen == base.chosen


@pytest.mark.parametrize("name", ["reach_5_1khz", "s_curve_8_200hz", "zigzag_5_50hz"])
def test_k_moves_at_most_one_across_5_em_seeds(name):
    ks = [fit(name, seed=s).selection.chosen for s in range(5)]
    assert max(ks) - min(ks) <= 1, ks


@pytest.mark.parametrize("name,rates", [("reach_5_1khz", (25.0, 50.0)),
                                        ("s_curve_2_1khz", (25.0, 50.0, 100.0)),
                                        ("arc_3_100hz", (25.0, 50.0, 100.0))])
def test_k_moves_at_most_one_across_fit_rates_25_to_100_hz(name, rates):
    ks = [fit(name, rate=r).selection.chosen for r in rates]
    assert max(ks) - min(ks) <= 1, ks


@pytest.mark.parametrize("name", sorted(SETS))
def test_training_loglik_never_falls_as_k_grows(name):
    sel = fit(name, (1, 20)).selection
    assert np.all(np.diff(sel.train_loglik) >= -EM_TOL), sel.train_loglik


@pytest.mark.parametrize("name", sorted(SETS))
def test_heldout_coverage_of_the_chosen_model(name):
    sel = fit(name).selection
    j = int(np.flatnonzero(sel.k_values == sel.chosen)[0])
    cov = sel.coverage[j]
    assert cov.shape == (SETS[name].n_demos,)
    assert np.all((cov >= 0) & (cov <= 1))
    # These sets vary smoothly across the path with a few % of timing variation: >= 90%.
    assert cov.mean() >= 0.9, cov


def test_an_odd_demonstration_scores_far_below_the_others():
    # Five reaches, one of them 3 cm off the others in the middle: its held-out score is far
    # below theirs (rlfd fit flags it), the others' are close to each other.
    demos = DemoSet("reach", 5, 100.0, 5.0, spread=0.002, seed=8).demos()
    t, x = arrays(demos)
    bump = np.sin(np.pi * np.clip((t[2] - 0.5) / 5.0, 0, 1)) ** 2
    x[2] = x[2] + 0.03 * bump[:, None] * np.array([0.0, 1.0])
    sel = fit_demonstrations(t, x, **PROFILE, options=FitOptions()).selection
    j = int(np.flatnonzero(sel.k_values == sel.chosen)[0])
    scores = sel.cv_score[j]
    others = np.delete(scores, 2)
    assert np.median(others) - scores[2] > 2.0
    assert others.max() - others.min() < 2.0


# -- ends -----------------------------------------------------------------------------------
def end_errors(result, demos):
    mu = result.schedule.mu
    start = np.mean([d.position[0] for d in demos], axis=0)
    end = np.mean([d.position[-1] for d in demos], axis=0)
    speed = np.linalg.norm(np.diff(mu[:51], axis=0), axis=1).max() / result.schedule.dt
    return (float(np.linalg.norm(mu[0] - start)), float(speed),
            float(np.linalg.norm(mu[-1] - end)))


@pytest.mark.parametrize("name", sorted(SETS))
def test_mean_path_starts_at_rest_at_the_mean_start_and_ends_at_the_mean_end(name):
    demos = SETS[name].demos()
    start_err, speed, end_err = end_errors(fit(name), demos)
    assert start_err <= 0.001 and speed <= 0.005 and end_err <= 0.001


def test_plain_gmr_misses_the_ends_that_blend_fixes():
    # The measurement behind the default (docs/method.md): demonstrations that start moving
    # at once (no rest before t = 0, as the simulated ones): the plain GMR mean starts off
    # the demonstrated start and moves; blend puts it there, at rest.
    demos = DemoSet("s_curve", 5, 100.0, 5.0, rest=0.0, spread=0.006, seed=6).demos()
    t, x = arrays(demos)
    # At K = 4, as the measurement was made (the plain GMR's miss shrinks as K grows: 0.2 mm
    # at the K the median rule picks here; blend's exactness does not depend on K).
    # GMR's band: the aligned band's mean starts at the demonstrations' mean start anyway.
    runs = {ends: fit_demonstrations(t, x, **PROFILE,
                                     options=FitOptions(ends=ends, k=4, band="gmr"))
            for ends in ("none", "blend")}
    plain, blended = (end_errors(runs[e], demos) for e in ("none", "blend"))
    assert plain[0] > 0.001 and plain[1] > 0.005
    assert blended[0] < 1e-9 and blended[1] <= 0.005 and blended[2] < 1e-9
    # Away from the ends the two mean paths are the same.
    a, b = runs["blend"].schedule, runs["none"].schedule
    inner = (a.t > 0.5) & (a.t < a.t[-1] - 0.5)
    np.testing.assert_array_equal(a.mu[inner], b.mu[inner])

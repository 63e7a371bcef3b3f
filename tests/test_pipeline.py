"""From demonstrations to model and schedule: time alignment, decimation, and the fitted mean
path against the demonstrations themselves."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import make_demos, min_jerk, via_curve
from rlfd_cli.model.pipeline import FitOptions, aligned_times, fit_demonstrations, fit_samples

PROFILE = {"f_max": 10.0, "k_max": 1800.0, "tau": 0.15}


def grid(start: float, duration: float, rate: float) -> np.ndarray:
    return start + np.arange(round(duration * rate) + 1) / rate


# -- time alignment --------------------------------------------------------------------------
def test_raw_alignment_shifts_each_trial_to_zero_and_ends_at_the_longest():
    times = [grid(5.0, 2.0, 100), grid(0.0, 3.0, 100), grid(1.5, 4.0, 100)]
    shifted, t_end = aligned_times(times, "raw")
    assert t_end == pytest.approx(4.0, abs=1e-12)
    for original, s in zip(times, shifted, strict=True):
        assert s[0] == 0.0
        np.testing.assert_allclose(s, original - original[0], atol=1e-12)
    assert [s[-1] for s in shifted] == pytest.approx([2.0, 3.0, 4.0], abs=1e-12)


def test_normalised_alignment_rescales_every_trial_to_the_mean_duration():
    times = [grid(5.0, 2.0, 100), grid(0.0, 3.0, 100), grid(1.5, 4.0, 100)]
    scaled, t_end = aligned_times(times, "normalised")
    assert t_end == pytest.approx(3.0, abs=1e-12)  # (2 + 3 + 4) / 3
    for original, s in zip(times, scaled, strict=True):
        assert s[0] == 0.0
        assert s[-1] == pytest.approx(3.0, abs=1e-12)
        d = original[-1] - original[0]
        np.testing.assert_allclose(s, (original - original[0]) * 3.0 / d, atol=1e-12)
        assert len(s) == len(original)


# -- decimation ------------------------------------------------------------------------------
@pytest.mark.parametrize("native,rate,n,expected_step", [
    (100.0, 25.0, 301, 4),      # 100 Hz -> every 4th sample
    (1000.0, 25.0, 3001, 40),   # 1 kHz -> every 40th
    (100.0, 30.0, 301, 3),      # 3.33 rounds to 3
    (100.0, 200.0, 301, 1),     # asking for more than recorded keeps everything
    (250.0, 25.0, 501, 10),
])
def test_decimation_count(native, rate, n, expected_step):
    t = np.arange(n) / native
    x = np.column_stack([t, -t])
    rows = fit_samples([t, t[: n // 2]], [x, x[: n // 2]], rate)
    per_trial = [-(-n // expected_step), -(-(n // 2) // expected_step)]  # ceil division
    assert rows.shape == (sum(per_trial), 3)
    np.testing.assert_array_equal(rows[: per_trial[0], 0], t[::expected_step])
    np.testing.assert_array_equal(rows[: per_trial[0], 1:], x[::expected_step])


# -- the whole fit ---------------------------------------------------------------------------
def fit(demos, **options):
    return fit_demonstrations([d.t for d in demos], [d.position for d in demos], **PROFILE,
                              options=FitOptions(**options))


def test_fit_counts_and_time_span_raw():
    demos = make_demos(3, durations=[2.0, 2.5, 3.0], seed=4)
    result = fit(demos, k=3, time_alignment="raw")
    assert result.t_end == pytest.approx(3.0, abs=1e-12)
    assert result.n_samples == 201 + 251 + 301
    assert result.n_fit_samples == 51 + 63 + 76  # every 4th sample at 25 Hz
    assert result.schedule.t[0] == 0.0
    assert result.schedule.t[-1] == pytest.approx(3.0, abs=1e-9)
    assert result.schedule.t.shape == (3001,)
    assert result.gmm.n_components == 3
    assert result.selection.rule == "fixed by --k 3"
    np.testing.assert_array_equal(result.selection.k_values, [3])


def test_fit_time_span_dtw_is_the_mean_duration_with_the_same_samples():
    demos = make_demos(3, durations=[2.0, 2.5, 3.0], seed=4)
    result = fit(demos, k=3)
    assert result.t_end == pytest.approx(2.5, abs=1e-12)
    assert result.n_fit_samples == 51 + 63 + 76  # decimated on the recorded clock
    assert result.schedule.t[-1] == pytest.approx(2.5, abs=1e-9)
    assert result.alignment is not None and len(result.alignment.warps) == 3


def test_fit_time_span_normalised():
    demos = make_demos(3, durations=[2.0, 2.5, 3.0], seed=4)
    result = fit(demos, k=3, time_alignment="normalised")
    assert result.t_end == pytest.approx(2.5, abs=1e-12)
    assert result.schedule.t[-1] == pytest.approx(2.5, abs=1e-9)
    # Every trial starts at 0 and ends at 2.5 s, so the GMM's time means lie inside [0, 2.5].
    assert (result.gmm.means[:, 0] > 0).all() and (result.gmm.means[:, 0] < 2.5).all()


def test_normalised_alignment_removes_speed_differences():
    # The same path at three speeds: normalised, the GMR mean at time s*T_mean is the path at
    # progress s; raw, the trials disagree at every intermediate time.
    demos = make_demos(3, durations=[2.4, 3.0, 3.6], noise=0.0, seed=0)
    mean_t = 3.0
    normalised = fit(demos, k=8, time_alignment="normalised").schedule
    raw = fit(demos, k=8, time_alignment="raw").schedule
    expected = via_curve(min_jerk(np.clip(normalised.t / mean_t, 0, 1)))
    err_norm = np.linalg.norm(normalised.mu - expected, axis=1).max()
    err_raw = np.linalg.norm(raw.mu[: normalised.t.size] - expected, axis=1).max()
    assert err_norm < 0.006
    assert err_raw > 3 * err_norm
    # Raw alignment turns the speed differences into spurious spatial variability.
    assert np.median(normalised.sigma_n) < 0.25 * np.median(raw.sigma_n)


def test_fitted_mean_follows_the_demonstrations_with_enough_components():
    demos = make_demos(5, noise=0.004, seed=0)
    result = fit(demos, k=10)
    average = np.mean([d.position for d in demos], axis=0)
    ticks = np.round(demos[0].t / 1e-3).astype(int)
    err = np.linalg.norm(result.schedule.mu[ticks] - average, axis=1)
    assert err.max() < 0.008
    # The learnt spread is of the order of the demonstrated one (4 mm trial offsets).
    assert 0.0005 < np.median(result.schedule.sigma_n) < 0.01


@pytest.mark.parametrize("seed", [0, 1])
def test_bic_chosen_model_follows_the_demonstrations(seed):
    demos = make_demos(5, noise=0.004, seed=seed)
    result = fit(demos, k_range=(1, 10))
    average = np.mean([d.position for d in demos], axis=0)
    ticks = np.round(demos[0].t / 1e-3).astype(int)
    err = np.linalg.norm(result.schedule.mu[ticks] - average, axis=1)
    assert err.max() < 0.010


def test_fit_is_deterministic():
    demos = make_demos(3, seed=9)
    a = fit(demos, k_range=(1, 4))
    b = fit(demos, k_range=(1, 4))
    np.testing.assert_array_equal(a.gmm.means, b.gmm.means)
    np.testing.assert_array_equal(a.schedule.k_t, b.schedule.k_t)


def test_fit_options_as_attrs():
    attrs = FitOptions(k=None, k_range=(2, 5), seed=3).as_attrs()
    assert attrs["k"] == -1 and attrs["k_range"] == [2, 5] and attrs["seed"] == 3
    assert FitOptions(k=4).as_attrs()["k"] == 4

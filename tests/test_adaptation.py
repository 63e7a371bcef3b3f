"""The adaptation law (rlfd_cli.model.adaptation): hand-computed steps, and property tests
of its bounds over random histories (issue 11, part 5: adaptation only lowers stiffness
below the learnt schedule, never below the floor, at a limited rate)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rlfd_cli.control.safety import SafetyLimits
from rlfd_cli.control.tnvic import control_table
from rlfd_cli.model.adaptation import (
    AdaptationLaw,
    adapt,
    adapted_stiffness,
    scale_floor,
    stretch_errors,
    tangent_normal_error,
    update_scales,
    window_centres,
    window_index,
)
from sim_helpers import make_schedule

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])
LAW = AdaptationLaw()


def test_one_step_by_hand():
    law = AdaptationLaw(forgetting=0.8, error_gain=0.5, dead_band=0.5, target_success=0.75,
                        success_gain=0.4, max_decrease=0.3, max_increase=0.5)
    previous = np.array([1.0, 0.6, 0.5, 0.5])
    z = np.array([0.2, 1.5, np.nan, 0.5])
    low = np.array([0.1, 0.1, 0.1, 0.7])
    new = update_scales(previous, z, 0.5, law, low)
    # window 0: 0.8*1.0 + 0 + 0.4*0.25 = 0.9; window 1: 0.48 + 0.5 + 0.1 = 1.08 -> rate limit
    # 0.6 + 0.5 = 1.1 -> bound 1.0; window 2: no data, kept; window 3: 0.4 + 0.1 = 0.5, but
    # the floor 0.7 wins.
    np.testing.assert_allclose(new, [0.9, 1.0, 0.5, 0.7])


def test_success_above_target_and_no_error_decays_at_the_limited_rate():
    law = AdaptationLaw(forgetting=0.5, max_decrease=0.1, success_gain=0.0)
    new = update_scales(np.ones(3), np.zeros(3), 1.0, law, np.zeros(3))
    np.testing.assert_allclose(new, 0.9)


def test_windows_cover_the_movement():
    centres = window_centres(10.0, 0.5)
    assert centres.shape == (20,) and centres[0] == pytest.approx(0.25)
    idx = window_index(np.array([0.0, 0.49, 0.5, 9.99, 10.0, 11.0]), 10.0, 20)
    assert idx.tolist() == [0, 0, 1, 19, 19, 19]


def test_stretch_errors_against_a_direct_count():
    rng = np.random.default_rng(3)
    grid = np.arange(2001) * 1e-3  # 2 s
    sigma_t, sigma_n = np.full(2001, 0.01), np.linspace(0.001, 0.003, 2001)
    runs = [(grid[:1500], rng.normal(0, 0.005, (1500, 2))), (grid, rng.normal(0, 0.004,
                                                                             (2001, 2)))]
    z_t, z_n = stretch_errors(grid, sigma_t, sigma_n, runs, 0.5, 0.9)
    assert z_t.shape == (4,)
    for j in range(4):
        pooled_t, pooled_n = [], []
        for t, e in runs:
            inside = (t >= 0.5 * j) & ((t < 0.5 * (j + 1)) if j < 3 else (t <= 2.0))
            i = np.rint(t[inside] / 1e-3).astype(int)
            pooled_t.append(np.abs(e[inside, 0]) / (3 * sigma_t[i]))
            pooled_n.append(np.abs(e[inside, 1]) / (3 * sigma_n[i]))
        assert z_t[j] == pytest.approx(np.quantile(np.concatenate(pooled_t), 0.9))
        assert z_n[j] == pytest.approx(np.quantile(np.concatenate(pooled_n), 0.9))


def test_a_stretch_no_run_reached_is_nan_and_keeps_its_scale():
    grid = np.arange(2001) * 1e-3
    sig = np.full(2001, 0.01)
    runs = [(grid[:600], np.zeros((600, 2)))]  # stopped at 0.6 s
    z_t, _ = stretch_errors(grid, sig, sig, runs, 0.5, 0.95)
    assert np.isfinite(z_t[:2]).all() and np.isnan(z_t[2:]).all()
    new = update_scales(np.array([1.0, 1.0, 0.7, 0.4]), z_t, 1.0, LAW, np.zeros(4))
    assert new[2] == 0.7 and new[3] == 0.4 and new[0] < 1.0


def test_tangent_normal_error_rotates_into_the_path_frame():
    theta = np.array([0.0, np.pi / 2])
    e = tangent_normal_error(np.array([[1.0, 2.0], [1.0, 2.0]]), np.zeros((2, 2)), theta)
    np.testing.assert_allclose(e, [[1.0, 2.0], [2.0, -1.0]], atol=1e-12)


def test_scale_one_gives_the_learnt_schedule_exactly_and_the_floor_holds():
    grid = np.arange(1001) * 1e-3
    k = np.linspace(50.0, 1800.0, 1001)
    centres = window_centres(1.0, 0.5)
    np.testing.assert_array_equal(adapted_stiffness(grid, k, centres, np.ones(2), 100.0)
                                  [k >= 100], k[k >= 100])
    low = adapted_stiffness(grid, k, centres, np.zeros(2), 100.0)
    np.testing.assert_array_equal(low, np.minimum(k, 100.0))  # floor, but never above k_L


def test_scale_floor_is_where_the_floor_holds_the_whole_window():
    grid = np.arange(1001) * 1e-3
    k = np.where(grid < 0.5, 400.0, 2000.0)
    np.testing.assert_allclose(scale_floor(grid, k, 100.0, 0.5), [0.25, 0.05])
    np.testing.assert_allclose(scale_floor(grid, k, 1000.0, 0.5), [1.0, 0.5])


def test_law_parameters_are_checked():
    with pytest.raises(ValueError, match="forgetting"):
        AdaptationLaw(forgetting=1.5)
    with pytest.raises(ValueError, match="success_rate"):
        update_scales(np.ones(2), np.zeros(2), 1.5, LAW, np.zeros(2))


# -- properties over random histories ---------------------------------------------------------
laws = st.builds(
    AdaptationLaw,
    window_s=st.sampled_from([0.2, 0.5, 1.0, 3.0]),
    forgetting=st.floats(0.5, 1.0), error_gain=st.floats(0.0, 3.0),
    dead_band=st.floats(0.0, 2.0), target_success=st.floats(0.05, 0.95),
    success_gain=st.floats(0.0, 2.0), max_decrease=st.floats(0.0, 0.5),
    max_increase=st.floats(0.0, 1.0), quantile=st.floats(0.5, 1.0))


@st.composite
def histories(draw):
    """A learnt schedule (k within [1, k_max]), a floor, and 1..12 sessions of random
    errors (some stretches unreached) and success rates."""
    law = draw(laws)
    n = draw(st.integers(50, 3000))
    k_max = draw(st.floats(1.0, 10_000.0))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    k_t = np.minimum(k_max, np.exp(rng.uniform(0, np.log(k_max) + 1, n)))
    k_n = np.minimum(k_max, np.exp(rng.uniform(0, np.log(k_max) + 1, n)))
    floor = draw(st.floats(1.0, 10_000.0))
    m = window_centres((n - 1) * 1e-3, law.window_s).shape[0]
    sessions = []
    for _ in range(draw(st.integers(1, 12))):
        z = rng.exponential(draw(st.floats(0.01, 5.0)), (2, m))
        z[rng.random((2, m)) < 0.1] = np.nan
        sessions.append((z, draw(st.floats(0.0, 1.0))))
    return law, np.arange(n) * 1e-3, k_t, k_n, min(floor, k_max), k_max, sessions


@SETTINGS
@given(histories())
def test_bounds_hold_over_random_histories(history):
    law, grid, k_t, k_n, floor, k_max, sessions = history
    m = window_centres(float(grid[-1]), law.window_s).shape[0]
    centres = window_centres(float(grid[-1]), law.window_s)
    scales = [np.ones(m), np.ones(m)]
    for z, success in sessions:
        for axis, k_learnt in ((0, k_t), (1, k_n)):
            low = scale_floor(grid, k_learnt, floor, law.window_s)
            new = update_scales(scales[axis], z[axis], success, law, low)
            assert np.all(new <= 1.0) and np.all(new >= np.minimum(low, 1.0) - 1e-15)
            # rate limit, wherever the bounds do not force a larger move
            free = (new > low + 1e-12) & (new < 1.0 - 1e-12)
            step = (new - scales[axis])[free]
            assert np.all(step >= -law.max_decrease - 1e-12)
            assert np.all(step <= law.max_increase + 1e-12)
            scales[axis] = new
            k = adapted_stiffness(grid, k_learnt, centres, new, floor)
            assert np.all(k <= k_learnt) and np.all(k <= k_max)  # never stiffer than learnt
            assert np.all(k >= np.minimum(floor, k_learnt))  # never below the floor
            assert np.all(k > 0) and np.isfinite(k).all()


@SETTINGS
@given(histories(), st.floats(0.0, 3.0), st.floats(0.0, 1.0))
def test_more_error_or_less_success_never_means_less_assistance(history, extra, drop):
    law, grid, k_t, _, floor, _, sessions = history
    m = window_centres(float(grid[-1]), law.window_s).shape[0]
    low = scale_floor(grid, k_t, floor, law.window_s)
    previous = np.clip(np.random.default_rng(0).uniform(0, 1, m), low, 1.0)
    z, success = sessions[0]
    base = update_scales(previous, z[0], success, law, low)
    assert np.all(update_scales(previous, z[0] + extra, success, law, low) >= base - 1e-12)
    assert np.all(update_scales(previous, z[0], success * (1 - drop), law, low)
                  >= base - 1e-12)


@SETTINGS
@given(histories())
def test_an_adapted_schedule_passes_the_safety_layer_unchanged(history):
    """The controller's cap never has to act on an adapted schedule: k <= k_max already."""
    law, grid, k_t, k_n, floor, k_max, sessions = history
    n = grid.shape[0]
    sigma = np.full(n, 0.005)
    runs = [(grid, np.zeros((n, 2)))]
    step = adapt(grid, sigma, sigma, k_t, k_n, None, runs, sessions[0][1], floor, law)
    schedule = make_schedule(np.zeros((n, 2)), 0.0, step.k_t, step.k_n, k_max=k_max)
    table = control_table(schedule, SafetyLimits(k_max=k_max))
    assert not [e for e in table.events if e["kind"] == "stiffness_capped"]
    np.testing.assert_array_equal(table.k_t, step.k_t)
    np.testing.assert_array_equal(table.k_n, step.k_n)


def test_adapt_needs_matching_previous_scales_and_a_positive_floor():
    grid = np.arange(1001) * 1e-3
    ones = np.ones(1001)
    with pytest.raises(ValueError, match="shape"):
        adapt(grid, ones, ones, ones, ones, (np.ones(3), np.ones(3)), [], 1.0, 1.0, LAW)
    with pytest.raises(ValueError, match="k_floor"):
        adapt(grid, ones, ones, ones, ones, None, [], 1.0, 0.0, LAW)


def test_profile_k_floor_is_optional_bounded_and_not_above_k_max(tmp_path):
    from rlfd_cli.errors import InputError
    from rlfd_cli.files.profile import load_profile
    from rlfd_cli.workflow.adapting import effective_floor

    base = "patient_id: P1\nf_max: 10.0\nk_max: 1800.0\ntau: 0.15\n"
    path = tmp_path / "p.yaml"
    path.write_text(base)
    assert load_profile(path).profile.k_floor is None
    assert effective_floor(load_profile(path).profile) == 100.0
    path.write_text(base.replace("1800.0", "50.0"))
    assert effective_floor(load_profile(path).profile) == 50.0  # default capped at k_max
    path.write_text(base + "k_floor: 250\n")
    assert effective_floor(load_profile(path).profile) == 250.0
    for bad, fragment in (("k_floor: 2000.0\n", "must not be above k_max"),
                          ("k_floor: 0.5\n", "greater than or equal to 1")):
        path.write_text(base + bad)
        with pytest.raises(InputError) as err:
            load_profile(path)
        assert f"{path}:5: k_floor" in str(err.value) and fragment in str(err.value)

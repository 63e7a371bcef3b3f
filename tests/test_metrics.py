"""Tests of rlfd_cli.metrics on hand-computed cases.

Every expected value is derived in the test (closed form or an independent numerical
integration) or quoted from the SPARC authors' reference implementation with its source.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rlfd_cli import metrics as m

# 5% of peak speed of a minimum-jerk movement: 30 s^2 (1 - s)^2 = 0.05 * 15 / 8, i.e.
# s (1 - s) = 1 / sqrt(320); the movement time is T (1 - 2 s) = T sqrt(1 - 4 s (1 - s)).
MINJERK_MT_FRACTION = math.sqrt(1.0 - 4.0 / math.sqrt(320.0))  # 0.881132...

# Minimum-jerk dimensionless jerk, derived by hand. With s = t / T:
#   x = D (10 s^3 - 15 s^4 + 6 s^5), v = (30 D / T) s^2 (1 - s)^2, v_peak = 15 D / (8 T),
#   d^2v/dt^2 = (60 D / T^3) (1 - 6 s + 6 s^2), int_0^1 (1 - 6 s + 6 s^2)^2 ds = 1/5, so
#   int_0^T (d^2v/dt^2)^2 dt = 3600 D^2 / T^5 / 5 = 720 D^2 / T^5 (Hogan & Sternad's 720 when
#   normalised by amplitude) and T^3 / v_peak^2 * 720 D^2 / T^5 = 720 * 64 / 225 = 204.8.
MINJERK_DJ = 720.0 * 64.0 / 225.0
MINJERK_LDLJ = -math.log(MINJERK_DJ)  # -5.32203...


def minjerk(t: np.ndarray, duration: float, amplitude: float, t0: float = 0.0):
    """Minimum-jerk distance (m) and speed (m/s) at times t, at rest outside [t0, t0+T]."""
    s = np.clip((t - t0) / duration, 0.0, 1.0)
    x = amplitude * (10 * s**3 - 15 * s**4 + 6 * s**5)
    v = 30.0 * amplitude / duration * s**2 * (1 - s) ** 2
    return x, v


def along(distance: np.ndarray, start, goal) -> np.ndarray:
    """Positions (n, 2) at the given distances along the straight line start -> goal."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    unit = (goal - start) / np.linalg.norm(goal - start)
    return start + distance[:, None] * unit


def rotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


# --------------------------------------------------------------------------- time and path


def test_straight_line_at_constant_speed():
    # 0.5 m (a 3-4-5 triangle: 0.3, 0.4) in 2 s at 0.25 m/s, sampled at 1 kHz.
    start, goal = np.array([0.1, 0.2]), np.array([0.4, 0.6])
    t = np.linspace(0.0, 2.0, 2001)
    x = along(0.25 * t, start, goal)
    assert m.duration(t) == pytest.approx(2.0, abs=1e-15)
    assert m.path_length(x) == pytest.approx(0.5, rel=1e-12)
    assert m.path_length_ratio(x, start, goal) == pytest.approx(1.0, rel=1e-12)
    assert m.movement_time(t, x) == pytest.approx(2.0, abs=1e-12)
    assert m.peak_speed(t, x) == pytest.approx(0.25, rel=1e-12)
    np.testing.assert_allclose(m.speed_profile(t, x), 0.25, rtol=1e-10)


def test_peak_speed_exact_on_a_non_uniform_grid():
    # np.gradient with sample times is exact for linear motion on any grid.
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 500))
    x = np.stack([0.3 * t, -0.4 * t], axis=1)
    np.testing.assert_allclose(m.speed_profile(t, x), 0.5, rtol=1e-9)


def test_l_shaped_path_ratio_is_sqrt2():
    # (0,0) -> (0.2,0) -> (0.2,0.2), 100 samples per leg: length 0.4, straight 0.2 sqrt(2).
    leg = np.linspace(0.0, 0.2, 101)
    x = np.concatenate([np.stack([leg, 0 * leg], 1), np.stack([0.2 + 0 * leg[1:], leg[1:]], 1)])
    assert m.path_length(x) == pytest.approx(0.4, rel=1e-12)
    assert m.path_length_ratio(x, [0.0, 0.0], [0.2, 0.2]) == pytest.approx(math.sqrt(2), 1e-12)


@pytest.mark.parametrize("angle", [math.pi / 2, math.pi])
def test_circle_arc(angle):
    # N chords of an arc of radius r and angle A: length exactly 2 r N sin(A / 2N); the
    # straight line between its ends is the chord 2 r sin(A / 2).
    r, n = 0.15, 1000
    phi = np.linspace(0.0, angle, n + 1)
    x = r * np.stack([np.cos(phi), np.sin(phi)], 1)
    length = 2 * r * n * math.sin(angle / (2 * n))
    assert m.path_length(x) == pytest.approx(length, rel=1e-12)
    assert length == pytest.approx(r * angle, rel=1e-6)
    ratio = m.path_length_ratio(x, x[0], x[-1])
    assert ratio == pytest.approx(length / (2 * r * math.sin(angle / 2)), rel=1e-12)
    assert ratio == pytest.approx(angle / (2 * math.sin(angle / 2)), rel=1e-6)  # pi/2 for half


def test_ratio_is_none_when_start_equals_goal():
    x = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.0]])
    assert m.path_length_ratio(x, [0.0, 0.0], [0.0, 0.0]) is None
    assert m.path_length(x) == pytest.approx(0.2)


points = st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=2, max_size=30).map(
    np.array
)


@settings(max_examples=60, deadline=None)
@given(points, st.floats(0, 2 * math.pi), st.floats(-1, 1), st.floats(-1, 1))
def test_path_length_invariant_under_rigid_motion(x, angle, dx, dy):
    moved = x @ rotation(angle).T + np.array([dx, dy])
    assert m.path_length(moved) == pytest.approx(m.path_length(x), rel=1e-9, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(points)
def test_ratio_at_least_one_from_start_to_goal(x):
    ratio = m.path_length_ratio(x, x[0], x[-1])
    if np.linalg.norm(x[-1] - x[0]) <= m.MIN_STRAIGHT_DISTANCE_M:
        assert ratio is None
    else:
        assert ratio >= 1.0 - 1e-12


# --------------------------------------------------------------------------- movement time


@pytest.mark.parametrize(("fs", "duration"), [(1000.0, 1.0), (100.0, 0.7), (1000.0, 2.3)])
def test_movement_time_of_minimum_jerk_with_rest(fs, duration):
    # 0.5 s of rest before and after; onset and end are the first/last samples strictly
    # above 5% of the peak, so each end is late/early by less than one sample period.
    t = np.arange(round((duration + 1.0) * fs) + 1) / fs
    dist, _ = minjerk(t, duration, 0.2, t0=0.5)
    x = along(dist, [0.0, 0.0], [0.6, 0.8])
    exact = MINJERK_MT_FRACTION * duration
    mt = m.movement_time(t, x)
    assert exact - 2.0 / fs < mt <= exact + 1e-6


def test_movement_time_absolute_threshold_and_no_movement():
    t = np.linspace(0.0, 1.0, 11)
    x = along(0.1 * t, [0, 0], [1, 0])  # 0.1 m/s throughout
    assert m.movement_time(t, x, 0.05, relative=False) == pytest.approx(1.0)
    assert m.movement_time(t, x, 0.2, relative=False) is None
    assert m.movement_time(t, np.zeros((11, 2))) is None
    # Round-off speeds of a handle held still (~1e-15 m/s here) are not a movement.
    rest = np.full((50, 2), 0.3)
    assert np.max(m.speed_profile(np.linspace(0, 1, 50), rest)) < m.MIN_MOVING_SPEED_M_PER_S
    assert m.movement_time(np.linspace(0, 1, 50), rest) is None
    with pytest.raises(ValueError):
        m.movement_time(t, x, -0.1)


# --------------------------------------------------------------------------- deviation


def test_deviation_from_a_constant_offset_mean():
    # The mean runs on a coarser grid; mu is linear in time so interpolation is exact. Every
    # sample is offset by (3, 4) mm: 5 mm, so RMS = max = 5 mm.
    grid_t = np.linspace(0.0, 1.0, 11)
    mu = np.stack([0.3 * grid_t, 0.1 + 0.2 * grid_t], 1)
    t = np.linspace(0.0, 1.0, 1001)
    x = np.stack([0.3 * t + 0.003, 0.1 + 0.2 * t + 0.004], 1)
    dev = m.deviation_from_mean(t, x, grid_t, mu)
    assert dev.rms_m == pytest.approx(0.005, rel=1e-9)
    assert dev.max_m == pytest.approx(0.005, rel=1e-9)


def test_deviation_rms_of_alternating_offsets():
    # Offsets 0 and 2 mm (normal to the path) alternately: RMS = 2 mm / sqrt(2), max 2 mm.
    grid_t = np.array([0.0, 1.0])
    mu = np.array([[0.0, 0.0], [1.0, 0.0]])
    t = np.linspace(0.0, 1.0, 100)
    offset = np.where(np.arange(100) % 2 == 0, 0.0, 0.002)
    x = np.stack([t, offset], 1)
    dev = m.deviation_from_mean(t, x, grid_t, mu)
    assert dev.rms_m == pytest.approx(0.002 / math.sqrt(2), rel=1e-12)
    assert dev.max_m == pytest.approx(0.002, rel=1e-12)


def test_samples_outside_the_grid_use_the_end_values():
    grid_t = np.array([1.0, 2.0])
    mu = np.array([[0.0, 0.0], [0.1, 0.0]])
    t = np.array([0.0, 0.5, 1.5, 3.0])
    x = np.array([[0.0, 0.0], [0.0, 0.01], [0.05, 0.0], [0.1, -0.02]])
    np.testing.assert_allclose(m.interpolate_mean(t, grid_t, mu)[:, 0], [0.0, 0.0, 0.05, 0.1])
    dev = m.deviation_from_mean(t, x, grid_t, mu)
    assert dev.max_m == pytest.approx(0.02)
    assert dev.rms_m == pytest.approx(math.sqrt((0.01**2 + 0.02**2) / 4))


# --------------------------------------------------------------------------- Mahalanobis band


def band_case(sigma_2x2: np.ndarray, deviations: np.ndarray, n_std: float = 3.0) -> float:
    """share_within_band for a mean at the origin and a constant covariance."""
    n = len(deviations)
    t = np.arange(n, dtype=float)
    grid_t = np.array([0.0, n])
    mu = np.zeros((2, 2))
    sigma = np.stack([sigma_2x2, sigma_2x2])
    return m.share_within_band(t, deviations, grid_t, mu, sigma, n_std)


def test_band_with_axis_aligned_covariance():
    sx, sy = 0.02, 0.005  # m
    cov = np.diag([sx**2, sy**2])
    d = np.array([[2 * sx, 0.0], [0.0, 4 * sy], [0.0, -2 * sy], [-4 * sx, 0.0]])
    dist = m.mahalanobis_distance(d, np.broadcast_to(cov, (4, 2, 2)))
    np.testing.assert_allclose(dist, [2.0, 4.0, 2.0, 4.0], rtol=1e-12)
    assert band_case(cov, d) == 0.5
    assert band_case(cov, d, n_std=4.5) == 1.0
    assert band_case(cov, d, n_std=1.5) == 0.0


def test_band_with_rotated_covariance():
    # Sigma = R diag(s1^2, s2^2) R^T, R a 30 degree rotation. Points along the eigenvectors
    # (the columns of R) at 2 and 4 standard deviations; and 2 * s2 along the major axis,
    # which is only 2 * s2 / s1 = 0.4 standard deviations there.
    s1, s2 = 0.025, 0.005
    r = rotation(math.radians(30))
    cov = r @ np.diag([s1**2, s2**2]) @ r.T
    major, minor = r[:, 0], r[:, 1]
    d = np.array([2 * s1 * major, 4 * s2 * minor, -4 * s1 * major, 2 * s2 * major, 4 * s2 * major])
    dist = m.mahalanobis_distance(d, np.broadcast_to(cov, (5, 2, 2)))
    np.testing.assert_allclose(dist, [2.0, 4.0, 4.0, 0.4, 0.8], rtol=1e-9)
    assert band_case(cov, d) == pytest.approx(3 / 5)
    # Ignoring the rotation would misjudge them: 2 * s1 * major has a y component of s1,
    # i.e. 5 * s2, under the unrotated covariance.
    unrotated = m.mahalanobis_distance(d, np.broadcast_to(np.diag([s1**2, s2**2]), (5, 2, 2)))
    assert unrotated[0] > 5.0


def test_band_interpolates_sigma_in_time():
    # Sigma = diag(1, 1) mm^2 at t = 0 and diag(9, 1) mm^2 at t = 2: at t = 1 the entries are
    # averaged, diag(5, 1) mm^2, so a 3 mm offset along x is 3 / sqrt(5) = 1.342 sigma.
    mm2 = 1e-6
    grid_t = np.array([0.0, 2.0])
    mu = np.zeros((2, 2))
    sigma = np.array([np.diag([1.0, 1.0]), np.diag([9.0, 1.0])]) * mm2
    cov = m.interpolate_covariance([1.0], grid_t, sigma)
    np.testing.assert_allclose(cov[0], np.diag([5.0, 1.0]) * mm2, rtol=1e-12)
    x = np.array([[0.003, 0.0]])
    assert m.share_within_band([1.0], x, grid_t, mu, sigma, n_std=1.35) == 1.0
    assert m.share_within_band([1.0], x, grid_t, mu, sigma, n_std=1.34) == 0.0
    assert m.share_within_band([0.0], x, grid_t, mu, sigma, n_std=2.9) == 0.0  # 3 sigma at t=0


def test_band_is_safe_for_singular_covariance():
    # No variance along y (zero, tiny, slightly negative): the variance is floored at 1e-12
    # times the largest one, (1e-8 m)^2, so a 1 um offset along y is 100 standard deviations
    # (outside); 1 sigma along x is inside; the mean itself is inside. No warnings
    # (RuntimeWarning is an error in this test suite) and no NaN.
    for cov in (np.diag([1e-4, 0.0]), np.diag([1e-4, 1e-40]), np.diag([1e-4, -1e-20])):
        d = np.array([[0.01, 0.0], [0.0, 1e-6], [0.0, 0.0]])
        dist = m.mahalanobis_distance(d, np.broadcast_to(cov, (3, 2, 2)))
        assert np.all(np.isfinite(dist))
        assert dist[0] == pytest.approx(1.0, rel=1e-9)
        assert dist[1] == pytest.approx(100.0, rel=1e-6)
        assert dist[2] == 0.0
        assert band_case(cov, d) == pytest.approx(2 / 3)
    zero = np.zeros((2, 2))
    assert band_case(zero, np.array([[0.0, 0.0], [1e-6, 0.0]])) == 0.5


@settings(max_examples=60, deadline=None)
@given(
    st.floats(1e-3, 1e3),
    st.floats(0, math.pi),
    st.floats(1e-3, 1.0),
    st.floats(1e-3, 1.0),
    st.floats(-3, 3),
    st.floats(-3, 3),
)
def test_mahalanobis_is_scale_and_rotation_invariant(scale, angle, s1, s2, a, b):
    # d = a s1 e1 + b s2 e2 has distance sqrt(a^2 + b^2) for Sigma with std s1, s2 along
    # e1, e2, at any rotation and after scaling d by c and Sigma by c^2.
    r = rotation(angle)
    cov = r @ np.diag([s1**2, s2**2]) @ r.T
    d = a * s1 * r[:, 0] + b * s2 * r[:, 1]
    dist = m.mahalanobis_distance((scale * d)[None], (scale**2 * cov)[None])
    assert dist[0] == pytest.approx(math.hypot(a, b), rel=1e-6, abs=1e-9)


# --------------------------------------------------------------------------- force, stiffness


def test_force_stats_on_hand_made_vectors():
    f = np.array([[3.0, 4.0], [0.0, 0.0], [-6.0, 8.0]])  # |F| = 5, 0, 10 N
    stats = m.force_stats(f)
    assert stats.peak_n == pytest.approx(10.0)
    assert stats.mean_n == pytest.approx(5.0)
    assert m.force_stats(None) == (None, None)
    assert m.force_stats(np.zeros((0, 2))) == (None, None)
    with pytest.raises(ValueError):
        m.force_stats(np.array([[np.nan, 1.0]]))


def test_mean_stiffness():
    ks = m.mean_stiffness([100.0, 200.0, 300.0], [50.0, 50.0])
    assert ks.k_t_n_per_m == pytest.approx(200.0)
    assert ks.k_n_n_per_m == pytest.approx(50.0)
    assert m.mean_stiffness(None, None) == (None, None)
    assert m.mean_stiffness([], [10.0]) == (None, 10.0)


# --------------------------------------------------------------------------- SPARC


def test_sparc_matches_the_reference_implementation_example():
    """Reference value from the authors' code: github siva82kb/SPARC, scripts/smoothness.py,
    docstring of ``sparc``: t = np.arange(-1, 1, 0.01); move = np.exp(-5 t^2);
    sparc(move, fs=100.) -> '-1.41403' (5 decimals). Ours: -1.4140312617."""
    t = np.arange(-1, 1, 0.01)
    value = m.sparc(np.exp(-5 * t**2), fs=100.0)
    assert value == pytest.approx(-1.41403, abs=5e-6)


def gaussian_sparc_closed_form() -> float:
    """SPARC of a Gaussian speed, from the definition (no FFT): v = exp(-t^2 / 2 s^2) has
    V(f)/V(0) = exp(-2 pi^2 s^2 f^2), which reaches 0.05 at f_c = sqrt(ln 20 / (2 pi^2 s^2));
    with u = f / f_c the normalised spectrum is 20^(-u^2), so SPARC = -int_0^1 sqrt(1 + (2 ln20
    u 20^(-u^2))^2) du for every s (hence also independent of duration). Integrated here by
    the trapezoidal rule on 200001 points."""
    u = np.linspace(0.0, 1.0, 200_001)
    ln20 = math.log(20.0)
    y = np.sqrt(1.0 + (2 * ln20 * u * np.exp(-ln20 * u**2)) ** 2)
    return -float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(u)))


def test_sparc_of_gaussian_matches_the_definition():
    """Derived check (no published number): closed-form Fourier transform of a Gaussian,
    arc length by independent integration: -1.4164583. At 1 kHz over +-3 s (9.5 standard
    deviations, so truncation is negligible) our value converges to it as the FFT grid is
    refined: padlevel 10 -> within 1e-4 (measured 6e-6); the default padlevel 4 has bins of
    1000 / 2^17 Hz = 0.6% of f_c = 1.23 Hz, and is within 2e-3 (measured 9e-4)."""
    exact = gaussian_sparc_closed_form()
    assert exact == pytest.approx(-1.416458, abs=1e-6)
    t = np.arange(-3, 3, 0.001)
    v = np.exp(-5 * t**2)  # s = 1 / sqrt(10)
    assert m.sparc(v, 1000.0, padlevel=10) == pytest.approx(exact, abs=1e-4)
    assert m.sparc(v, 1000.0) == pytest.approx(exact, abs=2e-3)


def minjerk_sparc_by_quadrature() -> float:
    """SPARC of the minimum-jerk speed 30 s^2 (1 - s)^2, s in [0, 1], from the definition:
    V(f) and dV/df by 64-point Gauss-Legendre quadrature of the Fourier integrals (exact up
    to rounding for this entire integrand), the cut-off f_c as the last crossing of 0.05
    below 10 Hz by bisection (the side lobes stay below 0.03), and the arc length
    int_0^f_c sqrt((1/f_c)^2 + (d|V|/df / |V(0)|)^2) df by the trapezoidal rule."""
    nodes, weights = np.polynomial.legendre.leggauss(64)
    s, w = 0.5 * (nodes + 1.0), 0.5 * weights
    v = 30.0 * s**2 * (1 - s) ** 2

    def spectrum(f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        phase = np.exp(-2j * np.pi * np.outer(f, s))
        return phase @ (w * v), phase @ (w * v * (-2j * np.pi * s))

    v0 = abs(spectrum(np.array([0.0]))[0][0])

    def level(f: float) -> float:
        return abs(spectrum(np.array([f]))[0][0]) / v0

    grid = np.linspace(0.0, 10.0, 10_001)
    amp = np.abs(spectrum(grid)[0]) / v0
    k = np.flatnonzero(amp >= 0.05)[-1]
    lo, hi = grid[k], grid[k + 1]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if level(mid) >= 0.05 else (lo, mid)
    fc = 0.5 * (lo + hi)
    f = np.linspace(0.0, fc, 20_001)
    val, dval = spectrum(f)
    slope = np.real(np.conj(val) * dval) / (np.abs(val) * v0)
    y = np.sqrt((1.0 / fc) ** 2 + slope**2)
    return -float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(f)))


def test_sparc_of_minimum_jerk_matches_the_definition():
    """Derived check (no published number): -1.4081776 by quadrature (cross-checked with
    scipy.integrate.quad while writing the test: -1.408177550704926). Our FFT values at
    1 kHz: padlevel 10 within 3e-4 (measured 1.3e-4 and 5e-5 for T = 1 and 1.7 s); default
    padlevel within 1e-2 (measured 5.8e-3; a bin is 3.7% of f_c = 1.668 / T Hz)."""
    exact = minjerk_sparc_by_quadrature()
    assert exact == pytest.approx(-1.4081776, abs=1e-6)
    for duration in (1.0, 1.7):
        t = np.arange(round(duration * 1000) + 1) / 1000.0
        _, v = minjerk(t, duration, 0.1)
        assert m.sparc(v, 1000.0, padlevel=10) == pytest.approx(exact, abs=3e-4)
        assert m.sparc(v, 1000.0) == pytest.approx(exact, abs=1e-2)


@settings(max_examples=50, deadline=None)
@given(st.floats(1e-3, 1e3))
def test_sparc_is_independent_of_amplitude(scale):
    t = np.arange(0, 1.001, 0.001)
    _, v = minjerk(t, 1.0, 0.1)
    v = v * (1 + 0.3 * np.sin(2 * np.pi * 3 * t))  # not only for the smoothest profile
    assert m.sparc(scale * v, 1000.0) == pytest.approx(m.sparc(v, 1000.0), abs=1e-12)


def test_sparc_is_independent_of_duration():
    """The authors' requirement that a smoothness measure be independent of duration (their
    repo's sparc_and_properties.ipynb, which shows the original SAL failing it, and
    monalysa.readthedocs.io "Movement Smoothness", property 1). Doubling the
    duration at a fixed rate doubles n and nfft, so the normalised frequency grid is the
    same: equal to 1e-5 (the reference example and its 0.5x, 2x, 4x versions). For other
    factors the FFT grid differs; the spread of minimum-jerk values over T = 0.5 .. 3 s is
    5.2e-3 at padlevel 4 and shrinks to 1e-4 at padlevel 10."""
    base = m.sparc(np.exp(-5 * np.arange(-1, 1, 0.01) ** 2), 100.0)
    for a in (0.5, 2.0, 4.0):
        t = np.arange(-a, a, 0.01)
        assert m.sparc(np.exp(-5 * (t / a) ** 2), 100.0) == pytest.approx(base, abs=1e-5)
    for padlevel, spread in ((4, 1e-2), (10, 2e-4)):
        values = []
        for duration in np.linspace(0.5, 3.0, 11):
            t = np.arange(round(duration * 1000) + 1) / 1000.0
            values.append(m.sparc(minjerk(t, duration, 0.1)[1], 1000.0, padlevel=padlevel))
        assert max(values) - min(values) < spread


def test_sparc_smoother_is_closer_to_zero():
    # 1, 2, 3, 4 overlapping minimum-jerk sub-movements of 1 s, 0.6 s apart, and a 6 Hz
    # tremor of 10% on a single one: each less smooth than the single movement.
    t = np.arange(0, 3.001, 0.001)
    subs = [minjerk(t, 1.0, 0.1, t0=0.6 * i)[1] for i in range(4)]
    values = [m.sparc(sum(subs[:k]), 1000.0) for k in (1, 2, 3, 4)]
    assert values == sorted(values, reverse=True)
    assert values[0] == pytest.approx(-1.4068, abs=1e-3)
    assert values[-1] < values[0] - 0.5
    tremor = subs[0] * (1 + 0.1 * np.sin(2 * np.pi * 6 * t))
    assert m.sparc(tremor, 1000.0) < values[0] - 0.2


def test_sparc_edge_cases():
    assert m.sparc(np.zeros(100), 1000.0) is None  # no movement
    assert m.sparc([0.1, 0.1], 1000.0) is None  # one bin below 10 Hz
    assert m.sparc([0.1], 1000.0) is None
    value = m.sparc(np.ones(50), 100.0)  # a rectangle: finite
    assert value is not None and math.isfinite(value) and value < -1.0
    for bad in (dict(fs=0.0), dict(fs=100.0, amp_th=1.0), dict(fs=100.0, padlevel=-1)):
        with pytest.raises(ValueError):
            m.sparc(np.ones(10), **bad)
    with pytest.raises(ValueError):
        m.sparc([1.0, np.nan], 100.0)


# --------------------------------------------------------------------------- LDLJ


@pytest.mark.parametrize(("duration", "amplitude"), [(1.0, 0.1), (0.7, 0.3), (2.0, 0.05)])
def test_ldlj_of_minimum_jerk_matches_closed_form(duration, amplitude):
    """-ln(204.8) = -5.32203 for any amplitude and duration (derivation at the top of this
    file). At 1 kHz our value is within 1e-4 from the speed and from the position (measured
    1e-5 .. 3e-5), and within 3e-3 at 100 Hz (measured 9e-4 .. 1.7e-3)."""
    for fs, tol in ((1000.0, 1e-4), (100.0, 3e-3)):
        t = np.arange(round(duration * fs) + 1) / fs
        dist, v = minjerk(t, duration, amplitude)
        x = along(dist, [0.1, 0.1], [0.7, 0.9])
        assert m.log_dimensionless_jerk(t, v) == pytest.approx(MINJERK_LDLJ, abs=tol)
        assert m.log_dimensionless_jerk(t, position=x) == pytest.approx(MINJERK_LDLJ, abs=tol)


def test_ldlj_matches_the_reference_implementation_example():
    """Reference value from the authors' code: github siva82kb/SPARC, scripts/smoothness.py,
    docstring of ``log_dimensionless_jerk``: t = np.arange(-1, 1, 0.01);
    move = np.exp(-5 t^2); log_dimensionless_jerk(move, fs=100.) -> '-5.81636'. That code
    takes the duration as n dt = 2.00 s where we take t[-1] - t[0] = 1.99 s, which adds
    exactly 3 ln(200 / 199) = 0.015038: expected -5.801322. It also sums the interior
    second differences times dt, where we integrate by the trapezoidal rule over all of
    [t1, t2] (the two end half-cells: measured -9.2e-5). Ours: -5.8014139."""
    t = np.arange(-1, 1, 0.01)
    expected = -5.81636 + 3 * math.log(200 / 199)
    assert m.log_dimensionless_jerk(t, np.exp(-5 * t**2)) == pytest.approx(expected, abs=2e-4)


def test_ldlj_less_smooth_is_more_negative():
    # Two minimum-jerk sub-movements of 1 s, 0.6 s apart, over the same 1.6 s as its own
    # movement, against one of 1.6 s.
    t = np.arange(0, 1.601, 0.001)
    one = minjerk(t, 1.6, 0.2)[1]
    two = minjerk(t, 1.0, 0.1)[1] + minjerk(t, 1.0, 0.1, t0=0.6)[1]
    assert m.log_dimensionless_jerk(t, one) == pytest.approx(MINJERK_LDLJ, abs=1e-4)
    assert m.log_dimensionless_jerk(t, two) < MINJERK_LDLJ - 0.5


def test_ldlj_edge_cases():
    t = np.linspace(0.0, 1.0, 11)
    assert m.log_dimensionless_jerk(t, np.zeros(11)) is None  # no movement
    assert m.log_dimensionless_jerk(t, np.full(11, 0.2)) is None  # zero jerk: LDLJ = +inf
    assert m.log_dimensionless_jerk(t[:2], [0.1, 0.2]) is None  # too short
    # Three samples 0.1 s apart, speed 0, 0.2, 0 m/s: d2v/dt2 = (0 - 2 * 0.2 + 0) / 0.1^2
    # = -40 m/s^3 throughout, T = 0.2 s, v_peak = 0.2 m/s, so
    # DJ = 0.2^3 / 0.2^2 * (-40)^2 * 0.2 = 64.
    value = m.log_dimensionless_jerk(t[:3], [0.0, 0.2, 0.0])
    assert value == pytest.approx(-math.log(64.0), rel=1e-12)
    with pytest.raises(ValueError):
        m.log_dimensionless_jerk(t)
    with pytest.raises(ValueError):
        m.log_dimensionless_jerk(t, np.zeros(11), position=np.zeros((11, 2)))


# --------------------------------------------------------------------------- all at once

KEYS = {
    "duration_s",
    "movement_time_s",
    "path_length_m",
    "path_length_ratio",
    "rms_path_deviation_m",
    "max_path_deviation_m",
    "rms_deviation_m",
    "max_deviation_m",
    "share_within_3sigma",
    "share_within_3sigma_of_path",
    "peak_force_n",
    "mean_force_n",
    "peak_speed_m_per_s",
    "sparc",
    "ldlj",
    "mean_k_t_n_per_m",
    "mean_k_n_n_per_m",
    "reaction_time_s",
    "initial_direction_error_rad",
    "initial_distance_ratio",
    "initial_speed_ratio",
    "speed_maxima",
}


def plain(result: dict) -> None:
    """Every value is a finite Python float or None (the speed maxima: an int count)."""
    assert set(result) == KEYS
    for key, value in result.items():
        kind = int if key == "speed_maxima" else float
        assert value is None or (type(value) is kind and math.isfinite(value)), key


def test_trajectory_metrics_of_a_minimum_jerk_reach():
    fs, duration, reach = 1000.0, 1.2, 0.25
    start, goal = np.array([0.0, 0.1]), np.array([0.15, 0.3])  # 0.25 m apart
    t = np.arange(round((duration + 0.6) * fs) + 1) / fs
    x = along(minjerk(t, duration, reach, t0=0.3)[0], start, goal)
    # Mean 2 mm off the path on a 2 ms grid (linear interpolation error < 1 um).
    grid_t = np.linspace(0.0, t[-1], 901)
    mu = along(minjerk(grid_t, duration, reach, t0=0.3)[0], start, goal) + np.array([0, 2e-3])
    sigma = np.broadcast_to(np.diag([1e-6, 1e-6]), (901, 2, 2))  # 1 mm std: 2 mm = 2 sigma
    force = np.stack([np.full(t.size, 3.0), np.full(t.size, 4.0)], 1)
    out = m.trajectory_metrics(
        t, x, force, start=start, goal=goal, grid_t=grid_t, mu=mu, sigma=sigma,
        k_t=[100.0, 300.0], k_n=[500.0],
    )  # fmt: skip
    plain(out)
    assert out["duration_s"] == pytest.approx(1.8)
    mt = out["movement_time_s"]
    # from the first sample above 5% to the first in the target whose tremor-free speed (a
    # 2 Hz low-pass) is back at or below it: that rounds off the stop of a reach this fast
    # (1.2 s; 12 ms later measured, metrics.segment), so up to 20 ms over the closed form
    assert MINJERK_MT_FRACTION * duration - 1e-3 < mt <= MINJERK_MT_FRACTION * duration + 0.020
    assert out["path_length_m"] == pytest.approx(reach, rel=1e-9)
    assert out["path_length_ratio"] == pytest.approx(1.0, rel=1e-9)
    assert out["rms_deviation_m"] == pytest.approx(0.002, rel=1e-3)
    assert out["max_deviation_m"] == pytest.approx(0.002, rel=1e-3)
    # The mean path is the segment A' B' = A B moved by e = (0, 2 mm); with u = (0.6, 0.8)
    # along A B, a sample x = A + s u has x - A' = s u - e, whose component along u is
    # s - 1.6 mm: past A' (s >= 1.6 mm) it is 2 mm * 0.6 = 1.2 mm across the path, before
    # it at |s u - e| = sqrt(s^2 - 3.2 mm s + 4 mm^2) from A' (2 mm at rest on A). RMS over
    # every 10th sample (metrics.PATH_SAMPLES).
    along_s = minjerk(t, duration, reach, t0=0.3)[0][:: m.PATH_SAMPLES]
    d = np.where(along_s >= 1.6e-3, 1.2e-3,
                 np.sqrt(np.maximum(along_s**2 - 3.2e-3 * along_s + 4e-6, 0.0)))
    assert out["rms_path_deviation_m"] == pytest.approx(np.sqrt(np.mean(d**2)), rel=1e-6)
    assert out["max_path_deviation_m"] == pytest.approx(0.002, rel=1e-6)
    assert out["share_within_3sigma"] == 1.0
    assert (out["peak_force_n"], out["mean_force_n"]) == pytest.approx((5.0, 5.0))
    assert out["peak_speed_m_per_s"] == pytest.approx(15 * reach / (8 * duration), rel=1e-5)
    assert (out["mean_k_t_n_per_m"], out["mean_k_n_n_per_m"]) == (200.0, 500.0)
    # Smoothness over the movement segment, onset to end (checked against the closed form
    # above): the sample above 5% of the peak first, and mt later.
    speed = m.speed_profile(t, x)
    onset = int(np.argmax(speed > 0.05 * speed.max()))
    seg = slice(onset, onset + round(mt * fs) + 1)
    assert out["sparc"] == pytest.approx(m.sparc(speed[seg], fs), abs=1e-9)
    assert out["ldlj"] == pytest.approx(m.log_dimensionless_jerk(t[seg], speed[seg]), abs=1e-9)
    assert -1.5 < out["sparc"] < -1.3
    assert out["ldlj"] > MINJERK_LDLJ  # the 5% tails are cut off: a little "smoother"


def test_trajectory_metrics_without_optional_inputs():
    t = np.linspace(0.0, 1.0, 101)
    x = along(0.2 * t, [0, 0], [1, 0])
    out = m.trajectory_metrics(t, x, start=[0.0, 0.0], goal=[0.2, 0.0])
    plain(out)
    for key in ("rms_path_deviation_m", "max_path_deviation_m", "rms_deviation_m",
                "max_deviation_m", "share_within_3sigma",
                "share_within_3sigma_of_path", "peak_force_n",
                "mean_force_n", "mean_k_t_n_per_m", "mean_k_n_n_per_m", "ldlj"):  # fmt: skip
        assert out[key] is None, key
    assert out["path_length_ratio"] == pytest.approx(1.0)
    assert out["sparc"] is not None
    with pytest.raises(ValueError):
        m.trajectory_metrics(t, x, start=[0, 0], goal=[1, 0], mu=np.zeros((101, 2)))


@pytest.mark.parametrize(
    "case", ["constant position", "two samples", "two equal samples", "one sample"]
)
def test_trajectory_metrics_edge_cases_are_nan_free(case):
    t, x = {
        "constant position": (np.linspace(0, 1, 50), np.full((50, 2), 0.3)),
        "two samples": (np.array([0.0, 0.001]), np.array([[0.0, 0.0], [0.001, 0.0]])),
        "two equal samples": (np.array([0.0, 0.001]), np.zeros((2, 2))),
        "one sample": (np.array([0.0]), np.zeros((1, 2))),
    }[case]
    grid_t = np.array([0.0, 1.0])
    mu = np.zeros((2, 2))
    sigma = np.zeros((2, 2, 2))  # fully degenerate band
    out = m.trajectory_metrics(
        t, x, np.zeros((len(t), 2)), start=[0.0, 0.0], goal=[0.0, 0.0],
        grid_t=grid_t, mu=mu, sigma=sigma, k_t=[0.0], k_n=[0.0],
    )  # fmt: skip
    plain(out)
    assert out["path_length_ratio"] is None  # start == goal
    assert out["ldlj"] is None and out["sparc"] is None
    if case == "two samples":
        assert out["peak_speed_m_per_s"] == pytest.approx(1.0)
        assert out["movement_time_s"] == pytest.approx(0.001)
    else:
        assert out["peak_speed_m_per_s"] < 1e-12  # round-off of a constant position
        assert out["movement_time_s"] is None


def test_invalid_inputs_raise():
    with pytest.raises(ValueError):
        m.duration([0.0, 0.0])  # not strictly increasing
    with pytest.raises(ValueError):
        m.peak_speed([0.0, 1.0], [[0.0, np.nan], [1.0, 0.0]])
    with pytest.raises(ValueError):
        m.path_length(np.zeros(3))
    with pytest.raises(ValueError):
        m.share_within_band([0.0], [[0.0, 0.0]], [0.0, 1.0], np.zeros((2, 2)), np.zeros((2, 3)))


# -- the band across the path, whatever the timing (share_within_3sigma_of_path) ------------
def _straight(sigma_t: float = 1e-4, sigma_n: float = 1e-3, n: int = 1001):
    """A mean path along x at 0.1 m/s on a 1 kHz grid, Sigma = diag(sigma_t^2, sigma_n^2)."""
    mu = np.column_stack([np.arange(n) * 1e-4, np.zeros(n)])
    return mu, np.tile(np.diag([sigma_t**2, sigma_n**2]), (n, 1, 1))


def test_tube_distance_is_the_normal_offset_in_sigma_n():
    mu, sigma = _straight()
    # between ticks (0.05 mm along: 0.5 sigma_t, which must not count) and y offsets by hand
    x = np.array([[0.05005, 0.0], [0.05005, 0.002], [0.02, -0.0029], [0.07, 0.0031],
                  [0.03, -0.005]])
    np.testing.assert_allclose(m.tube_distance(x, mu, sigma), [0.0, 2.0, 2.9, 3.1, 5.0],
                               rtol=1e-9, atol=1e-9)
    # a missing sample (NaN) is outside, and the others are measured as before
    gap = np.vstack([x[:2], [[np.nan, 0.0]], x[2:]])
    np.testing.assert_allclose(m.tube_distance(gap, mu, sigma),
                               [0.0, 2.0, np.inf, 2.9, 3.1, 5.0], rtol=1e-9, atol=1e-9)


def test_tube_share_does_not_depend_on_the_timing():
    """A run 1 mm beside the path, at twice the pace and then backwards: all of it is inside
    3 sigma_n across the path, though at the clock's time it is far from mu(t)."""
    mu, sigma = _straight()
    t = np.arange(1001) * 1e-3
    x = np.column_stack([np.concatenate([np.arange(501) * 2e-4, (500 - np.arange(500)) * 2e-4]),
                         np.full(1001, 1e-3)])
    assert m.share_within_tube(x, mu, sigma) == 1.0
    assert m.share_within_band(t, x, t, mu, sigma) < 0.1  # the clock's band: timing counts
    out = m.trajectory_metrics(t, x, start=mu[0], goal=mu[-1], grid_t=t, mu=mu, sigma=sigma)
    assert out["share_within_3sigma_of_path"] == 1.0


def test_tube_distance_on_an_arc_and_where_the_path_stands_still():
    r, s = 0.1, 1e-3
    angle = np.linspace(0.0, math.pi / 2, 1801)  # 30 deg is tick 600
    mu = np.column_stack([r * np.cos(angle), r * np.sin(angle)])
    sigma = np.tile(np.diag([s**2, (2 * s) ** 2]), (len(mu), 1, 1))
    a = math.radians(30)  # 2.5 mm outside the arc: along the radius, the normal there
    x = np.array([[(r + 0.0025) * math.cos(a), (r + 0.0025) * math.sin(a)]])
    # the normal at 30 deg is (cos, sin) 30 deg: sigma_n^2 = cos^2 s^2 + sin^2 (2 s)^2
    sigma_n = math.sqrt(math.cos(a) ** 2 * s**2 + math.sin(a) ** 2 * 4 * s**2)
    np.testing.assert_allclose(m.tube_distance(x, mu, sigma), [0.0025 / sigma_n], rtol=1e-4)
    # a path that stands still (no heading): the Mahalanobis distance under Sigma there,
    # 2 sd along x (s) and 1.5 sd along y (2 s): sqrt(2^2 + 1.5^2) = 2.5
    still = np.tile([0.2, 0.1], (50, 1))
    d = np.array([[0.2 + 2 * s, 0.1 + 3 * s]])
    np.testing.assert_allclose(m.tube_distance(d, still, sigma[:50]), [2.5], rtol=1e-9)

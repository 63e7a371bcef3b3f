"""The standard reaching measures (rlfd_cli.metrics.reaching_measures) and the minimal
detectable change, against cases computed by hand (closed forms of minimum-jerk reaches)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rlfd_cli.metrics import (
    minimal_detectable_change,
    reaching_measures,
    speed_extrema,
    trajectory_metrics,
)

DT = 1e-3


def min_jerk(a: np.ndarray, b: np.ndarray, duration: float) -> np.ndarray:
    """A minimum-jerk reach from a to b over ``duration`` s, sampled every DT (both ends)."""
    s = np.arange(round(duration / DT) + 1) * DT / duration
    shape = 10 * s**3 - 15 * s**4 + 6 * s**5
    return a + shape[:, None] * (b - a)


def hold(p: np.ndarray, duration: float) -> np.ndarray:
    return np.repeat(p[None, :], round(duration / DT), axis=0)


# The 5 % onset of a minimum-jerk reach: speed 30 s^2 (1-s)^2 D/T = 0.05 * 1.875 D/T, so
# s (1 - s) = sqrt(0.05 * 1.875 / 30) and s = (1 - sqrt(1 - 4 sqrt(0.003125))) / 2.
S_ONSET = (1 - math.sqrt(1 - 4 * math.sqrt(0.05 * 1.875 / 30))) / 2


def test_straight_minimum_jerk_reach() -> None:
    a, b = np.array([0.0, 0.0]), np.array([0.12, 0.16])  # D = 0.2 m
    big_d, big_t, rest = 0.2, 0.8, 0.35
    x = np.vstack([hold(a, rest), min_jerk(a, b, big_t), hold(b, 0.4)])
    t = np.arange(x.shape[0]) * DT
    m = reaching_measures(t, x, b)
    assert m is not None
    assert m.reaction_time_s == pytest.approx(rest + S_ONSET * big_t, abs=1.5 * DT)
    assert m.initial_direction_error_rad == pytest.approx(0.0, abs=1e-9)
    assert m.initial_speed_ratio == pytest.approx(1.0)
    assert m.initial_distance_ratio == pytest.approx(1.0)
    assert m.speed_maxima == 1
    full = trajectory_metrics(t, x, start=a, goal=b)
    assert full["peak_speed_m_per_s"] == pytest.approx(1.875 * big_d / big_t, rel=1e-5)
    assert full["path_length_ratio"] == pytest.approx(1.0, rel=1e-9)
    # the end: in B and slow on the tremor-free speed (a 2 Hz low-pass), which rounds off the
    # stop of a reach this fast (0.8 s): 28 ms after the measured speed's 5 % point when this
    # was written (a 10 s reach: within a tick, test_metrics_path_and_end)
    assert big_t * (1 - 2 * S_ONSET) - DT <= full["movement_time_s"] \
        <= big_t * (1 - 2 * S_ONSET) + 0.035
    assert full["reaction_time_s"] == m.reaction_time_s


@pytest.mark.parametrize("angle_deg", [0.0, 20.0, 55.0])
def test_two_submovements_via_a_point_off_the_line(angle_deg: float) -> None:
    """A -> V (angle off the line to B) in T1, then V -> B in T2: the speed drops to 0 at V,
    so the initial phase ends there."""
    a, b = np.array([0.0, 0.0]), np.array([0.3, 0.0])
    alpha = math.radians(angle_deg)
    d1, t1, t2 = 0.15, 0.6, 0.5
    v = a + d1 * np.array([math.cos(alpha), math.sin(alpha)])
    d2 = float(np.linalg.norm(b - v))
    x = np.vstack([hold(a, 0.2), min_jerk(a, v, t1)[:-1], min_jerk(v, b, t2), hold(b, 0.3)])
    t = np.arange(x.shape[0]) * DT
    m = reaching_measures(t, x, b)
    assert m is not None
    assert m.speed_maxima == 2
    peak1, peak2 = 1.875 * d1 / t1, 1.875 * d2 / t2
    # measured from the hand at onset (5 % of the larger peak, on the first leg), a
    # fraction shape(s) along it: 30 s^2 (1 - s)^2 d1 / t1 = 0.05 max(peak1, peak2)
    q = math.sqrt(0.05 * max(peak1, peak2) * t1 / (30 * d1))
    s_on = (1 - math.sqrt(1 - 4 * q)) / 2
    shape = 10 * s_on**3 - 15 * s_on**4 + 6 * s_on**5
    aim = b - (a + shape * (v - a))
    expected = math.atan2(aim[0] * v[1] - aim[1] * v[0], float(np.dot(aim, v)))
    assert m.initial_direction_error_rad == pytest.approx(abs(expected), abs=1e-4)
    assert m.initial_speed_ratio == pytest.approx(peak1 / max(peak1, peak2), rel=1e-4)
    # the path from onset: about all of the first leg, of both legs' length
    assert m.initial_distance_ratio == pytest.approx(d1 / (d1 + d2), abs=2e-3)
    full = trajectory_metrics(t, x, start=a, goal=b)
    assert full["path_length_ratio"] == pytest.approx((d1 + d2) / 0.3, rel=1e-6)
    # central differences: relative error (dt/T)^2 * 15/6 / 1.875 = 5e-6 at T = 0.5 s
    assert full["peak_speed_m_per_s"] == pytest.approx(max(peak1, peak2), rel=2e-5)


def test_reach_away_from_the_target_has_error_pi() -> None:
    a, b = np.array([0.0, 0.0]), np.array([0.1, 0.0])
    x = np.vstack([hold(a, 0.1), min_jerk(a, np.array([-0.1, 0.0]), 0.5)])
    t = np.arange(x.shape[0]) * DT
    m = reaching_measures(t, x, b)
    assert m is not None and m.initial_direction_error_rad == pytest.approx(math.pi)


def test_no_movement_has_no_measures() -> None:
    t = np.arange(100) * DT
    x = np.zeros((100, 2))
    assert reaching_measures(t, x, np.array([0.1, 0.0])) is None
    metrics = trajectory_metrics(t, x, start=x[0], goal=np.array([0.1, 0.0]))
    assert metrics["reaction_time_s"] is None and metrics["speed_maxima"] is None


def _extrema_every_sample(v: list[float], delta: float) -> tuple[list[int], list[int]]:
    """The same hysteresis rule as its definition says, checked at every sample."""
    maxima, minima, lo, hi, rising = [], [], 0, 0, True
    for i in range(1, len(v)):
        if rising:
            if v[i] > v[hi]:
                hi = i
            if v[hi] - v[i] >= delta and v[hi] - v[lo] >= delta:
                maxima.append(hi)
                rising, lo = False, i
        else:
            if v[i] < v[lo]:
                lo = i
            if v[i] - v[lo] >= delta:
                minima.append(lo)
                rising, hi = True, i
    return maxima, minima


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 20), min_size=2, max_size=60), st.integers(1, 8))
def test_extrema_from_turning_points_equal_every_sample(values: list[int], delta: int) -> None:
    v = [float(x) for x in values]
    assert speed_extrema(np.array(v), float(delta)) == _extrema_every_sample(v, float(delta))


def test_minimal_detectable_change_by_hand() -> None:
    # s = 1 in both visits, n = 3: SEM of a mean 1/sqrt(3), MDC95 = 1.96 sqrt(2/3)
    change, mdc = minimal_detectable_change([1.0, 2.0, 3.0], [4.0, 5.0, 6.0])
    assert change == pytest.approx(3.0)
    assert mdc == pytest.approx(1.96 * math.sqrt(2 / 3))
    # unequal sizes: pooled variance (2*1 + 1*0.5)/3, then 1.96 sqrt(s2/3 + s2/2)
    change, mdc = minimal_detectable_change([1.0, 2.0, 3.0], [1.0, 2.0])
    pooled = (2 * 1.0 + 1 * 0.5) / 3
    assert change == pytest.approx(1.5 - 2.0)
    assert mdc == pytest.approx(1.96 * math.sqrt(pooled / 3 + pooled / 2))
    assert minimal_detectable_change([1.0], [1.0, 2.0]) is None

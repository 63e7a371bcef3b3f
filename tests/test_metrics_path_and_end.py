"""The distance from the mean path (metrics.path_deviation, ``rms_path_deviation_m``) and
the end of a movement (metrics.movement_bounds, ``movement_time_s``), against cases built
and computed by hand: no expected value here comes from the function under test.

Issue 22's review: the report's "deviation from the mean" compared the hand with mu at the
same clock time (66 mm on a hairpin run that stayed 4.7 mm from the path), and a tremor at
B hovering around 5 % of the peak speed made the movement time 15.5 s for a reach over by
10.8 s."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlfd_cli import metrics as m

DT = 1e-3


def min_jerk(a: np.ndarray, b: np.ndarray, duration: float) -> np.ndarray:
    """A minimum-jerk reach from a to b over ``duration`` s, every DT, both ends included."""
    s = np.arange(round(duration / DT) + 1) * DT / duration
    return a + (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None] * (b - a)


def hold(p: np.ndarray, duration: float) -> np.ndarray:
    return np.repeat(np.asarray(p, dtype=float)[None, :], round(duration / DT), axis=0)


def hairpin(n: int, phase: np.ndarray | None = None) -> np.ndarray:
    """A hairpin path (n, 2) m: 0.2 m up x2 = 0, a half circle of radius 0.05 m about
    (0.05, 0.2), 0.2 m down x2 = 0.1; ``phase`` (n,) in [0, 1] is the share of the path's
    length reached at each sample (default: uniform)."""
    r, leg = 0.05, 0.2
    total = 2 * leg + math.pi * r
    s = (np.linspace(0.0, 1.0, n) if phase is None else phase) * total
    out = np.empty((s.size, 2))
    up, turn = s <= leg, (s > leg) & (s <= leg + math.pi * r)
    down = ~(up | turn)
    out[up] = np.column_stack([np.zeros(up.sum()), s[up]])
    angle = (s[turn] - leg) / r  # 0 .. pi, from (0, 0.2) over the top to (0.1, 0.2)
    out[turn] = np.column_stack([r - r * np.cos(angle), leg + r * np.sin(angle)])
    out[down] = np.column_stack([np.full(down.sum(), 2 * r), leg - (s[down] - leg - math.pi * r)])
    return out


# --------------------------------------------------------------------------- path distance


@pytest.mark.parametrize("d", [0.0, 0.001, 0.0047, 0.02])
def test_a_run_offset_by_d_from_a_straight_path_is_d_from_it(d: float) -> None:
    """mu along x1 from 0 to 0.3 m, the run the same at x2 = d: d from the path at every
    sample (and, at the same timing, d from mu(t) too)."""
    grid_t = np.arange(10001) * DT
    mu = np.column_stack([0.03 * grid_t, np.zeros_like(grid_t)])
    x = mu + np.array([0.0, d])
    dev = m.path_deviation(x, mu)
    assert dev.rms_m == pytest.approx(d, abs=1e-12)
    assert dev.max_m == pytest.approx(d, abs=1e-12)
    clock = m.deviation_from_mean(grid_t, x, grid_t, mu)
    assert clock.rms_m == pytest.approx(d, abs=1e-12)


def test_a_run_at_half_pace_is_on_the_path_but_far_from_mu_at_the_same_moment() -> None:
    """mu(t) = A + (B - A) t / T on [0, T] (B held after); the run goes A -> B in 2T. On
    the path at every sample: 0. At the same moment: |x - mu(t)| = L t / (2T) up to T,
    then L (1 - t / (2T)) from B; the mean of its square over [0, 2T] is
    (L^2 T / 12 + L^2 T / 12) / (2T) = L^2 / 12, RMS L / sqrt(12) (0.2887 L), max L / 2."""
    big_t, big_l = 5.0, 0.2
    grid_t = np.arange(round(big_t / DT) + 1) * DT
    a, b = np.array([0.05, 0.05]), np.array([0.05 + 0.12, 0.05 + 0.16])  # L = 0.2 m
    mu = a + (grid_t / big_t)[:, None] * (b - a)
    t = np.arange(round(2 * big_t / DT) + 1) * DT
    x = a + (t / (2 * big_t))[:, None] * (b - a)
    on_path = m.path_deviation(x, mu)
    assert on_path.rms_m < 1e-12 and on_path.max_m < 1e-12
    clock = m.deviation_from_mean(t, x, grid_t, mu)
    assert clock.rms_m == pytest.approx(big_l / math.sqrt(12.0), rel=1e-3)
    assert clock.max_m == pytest.approx(big_l / 2, rel=1e-6)
    full = m.trajectory_metrics(t, x, start=a, goal=b, grid_t=grid_t, mu=mu)
    assert full["rms_path_deviation_m"] < 1e-12
    assert full["rms_deviation_m"] == pytest.approx(big_l / math.sqrt(12.0), rel=1e-3)


def test_a_hairpin_at_another_pace_and_offset_outwards_on_the_turn() -> None:
    """The review's case: on a hairpin, a run at another pace (slow up the first leg, fast
    down the second) is tens of mm from mu(t) while on the path; moved outwards by d on the
    half circle (radius r + d about the same centre) it is d from the path there."""
    n = 10001  # mu: 10 s at 1 kHz
    mu = hairpin(n)
    u = np.linspace(0.0, 1.0, 16001)  # the run: 16 s, the share of the path it has reached
    phase = u**2 * (3 - 2 * u)  # slow start and end, another pace throughout
    x = hairpin(u.size, phase)
    on_path = m.path_deviation(x, mu)
    # the polyline's chords (PATH_CHORD_M = 2 mm) sag c^2 / (8 r) = 0.01 mm on the turn
    assert on_path.max_m < 0.002**2 / (8 * 0.05) + 1e-9
    grid_t = np.arange(n) * DT
    t = np.arange(u.size) * DT
    clock = m.deviation_from_mean(t, x, grid_t, mu)
    assert clock.rms_m > 0.03  # far from mu(t) at the same moment, on the path all along
    # outwards on the turn by d: the run's samples there are d from the path
    d, r, leg = 0.003, 0.05, 0.2
    angle = np.linspace(0.0, math.pi, 4001)
    arc = np.column_stack([r - (r + d) * np.cos(angle), leg + (r + d) * np.sin(angle)])
    out = m.path_deviation(arc, mu)
    assert out.rms_m == pytest.approx(d, abs=0.002**2 / (8 * r) + 1e-9)
    assert out.max_m == pytest.approx(d, abs=0.002**2 / (8 * r) + 1e-9)


def test_a_sample_beyond_the_end_of_the_path_is_measured_to_its_end_point() -> None:
    """mu from (0, 0) to (0.1, 0); samples at (0.13, 0.04) and (-0.03, 0) are 0.05 m and
    0.03 m from the nearest end point: RMS sqrt((0.05^2 + 0.03^2) / 2), max 0.05 m."""
    mu = np.column_stack([np.linspace(0.0, 0.1, 101), np.zeros(101)])
    x = np.array([[0.13, 0.04], [0.13, 0.04], [-0.03, 0.0]])  # every 10th: rows 0 only
    assert m.path_deviation(x[:1], mu).max_m == pytest.approx(0.05, abs=1e-12)
    both = np.vstack([np.repeat(x[:1], 10, axis=0), np.repeat(x[2:], 10, axis=0)])
    dev = m.path_deviation(both, mu)  # samples 0 and 10: one of each
    assert dev.rms_m == pytest.approx(math.sqrt((0.05**2 + 0.03**2) / 2), abs=1e-12)
    assert dev.max_m == pytest.approx(0.05, abs=1e-12)


def test_path_deviation_needs_plane_points_and_trajectory_metrics_skips_it_off_the_plane(
) -> None:
    with pytest.raises(ValueError, match="planar"):
        m.path_deviation(np.zeros((5, 3)), np.zeros((5, 3)))
    t = np.arange(11) * 0.1
    x = np.column_stack([t, t, t]) * 0.01
    out = m.trajectory_metrics(t, x, start=x[0], goal=x[-1], grid_t=t, mu=x)
    assert out["rms_path_deviation_m"] is None and out["rms_deviation_m"] == 0.0


# --------------------------------------------------------------------------- movement end

# The 5 % points of a minimum-jerk reach: 30 s^2 (1 - s)^2 = 0.05 * 1.875, so s (1 - s) =
# sqrt(0.003125); the reach moves above 5 % of its peak for T (1 - 2 s_on).
S_ON = (1 - math.sqrt(1 - 4 * math.sqrt(0.05 * 1.875 / 30))) / 2


def reach_then_tremor(big_t: float, amplitude: float, freq: float, quarter: bool,
                      at_entry: bool = False, rest: float = 0.4, after: float = 5.0
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, x, B): rest at A, a minimum-jerk reach of 0.2 m to B in ``big_t`` s, then
    ``after`` s at B, with a tremor of ``amplitude`` m per axis at ``freq`` Hz that fades
    in over 0.3 s (a raised cosine) from the end of the reach, or (``at_entry``) from the
    moment the hand comes within 10 mm of B (so that it is on while the reach ends);
    ``quarter``: the axes a quarter period apart (the hand circles: its speed 2 pi f A
    never drops), else in phase (a line: the speed dips to 0 twice a period)."""
    a, b = np.array([0.05, 0.05]), np.array([0.17, 0.21])
    x = np.vstack([hold(a, rest), min_jerk(a, b, big_t), hold(b, after)])
    t = np.arange(x.shape[0]) * DT
    begin = rest + big_t
    if at_entry:
        begin = t[np.argmax(np.hypot(*(x - b).T) <= 0.01)]
    tt = np.clip(t - begin, 0.0, None)
    fade = np.where(tt < 0.3, 0.5 - 0.5 * np.cos(np.pi * tt / 0.3), 1.0) * (tt > 0)
    shift = math.pi / 2 if quarter else 0.0
    wobble = np.column_stack([np.sin(2 * np.pi * freq * tt), np.sin(2 * np.pi * freq * tt + shift)])
    return t, x + amplitude * fade[:, None] * wobble, b


def test_a_tremor_at_b_hovering_around_the_threshold_does_not_prolong_the_movement() -> None:
    """The review's case: a 10 s reach (peak 1.875 D / T = 37.5 mm/s, 5 %: 1.875 mm/s),
    then a tremor at B whose speed swings 0..3.1 mm/s about that 5 % (0.1 mm at 5 Hz, in
    line). The movement time is the reach's T (1 - 2 s_on), within a tick (the end is the
    first sample back at or below 5 %); the speed-only end ran to the end of the record."""
    big_t = 10.0
    t, x, b = reach_then_tremor(big_t, 0.0001, 5.0, quarter=False)
    expected = big_t * (1 - 2 * S_ON)
    got = m.trajectory_metrics(t, x, start=x[0], goal=b, goal_radius=0.01)
    assert got["movement_time_s"] == pytest.approx(expected, abs=1.5 * DT)
    assert got["speed_maxima"] == 1  # the tremor's wiggles at B are not sub-movements
    assert got["reaction_time_s"] == pytest.approx(0.4 + S_ON * big_t, abs=1.5 * DT)
    speed_only = m.movement_time(t, x)  # first to last sample above 5 %: the old end
    assert speed_only > expected + 4.0
    bounds = m.movement_bounds(t, x, b, 0.01)
    assert bounds is not None and bounds.in_target


@pytest.mark.parametrize(("amplitude", "freq"), [(0.002, 4.0), (0.002, 6.0), (0.003, 5.0),
                                                 (0.003, 10.0), (0.005, 5.0)])
@pytest.mark.parametrize("quarter", [True, False])
def test_a_tremor_of_a_few_mm_on_while_the_reach_ends(amplitude: float, freq: float,
                                                      quarter: bool) -> None:
    """A 10 s reach with a tremor of a few mm from the moment the hand comes within 10 mm
    of B, so it is on while the reach ends. Circling (axes a quarter period apart), the
    hand's speed 2 pi f A (50-157 mm/s) never falls below 5 % of the reach's peak
    (1.9 mm/s) and exceeds the peak itself; in line, it stops for an instant twice a
    period while the hand still comes in. The end, judged on the tremor-free speed and
    against the reach's peak before the hand reached B, is the reach's own within 20 ms
    (at most 17 ms when this test was written, at 4-5 Hz where the 2 Hz low-pass leaks
    most); the speed-only end runs to the end of the record."""
    big_t = 10.0
    t, x, b = reach_then_tremor(big_t, amplitude, freq, quarter=quarter, at_entry=True)
    entered = t[np.argmax(np.hypot(*(x - b).T) <= 0.01)]
    assert entered + 0.3 < 0.4 + big_t * (1 - S_ON)  # the tremor is on when the reach ends
    if quarter:
        speed = m.speed_profile(t, x)
        assert speed[t > entered + 0.3].min() > 0.05 * 1.875 * 0.2 / big_t  # never slow
    got = m.trajectory_metrics(t, x, start=x[0], goal=b, goal_radius=0.01)
    assert got["movement_time_s"] == pytest.approx(big_t * (1 - 2 * S_ON), abs=0.020)
    assert m.movement_time(t, x) > big_t * (1 - 2 * S_ON) + 4.0  # the speed-only end


def test_a_hand_that_stops_short_of_b_ends_where_it_stopped() -> None:
    """A 10 s reach to P, 30 mm short of B (outside its 10 mm): never in the target, so
    the end is the last sample whose tremor-free speed is above 5 % of the peak, i.e. the
    reach's own 5 % point, within two ticks; in_target False."""
    a, p, b = np.array([0.0, 0.0]), np.array([0.2, 0.0]), np.array([0.23, 0.0])
    big_t = 10.0
    x = np.vstack([hold(a, 0.4), min_jerk(a, p, big_t), hold(p, 3.0)])
    t = np.arange(x.shape[0]) * DT
    bounds = m.movement_bounds(t, x, b, 0.01)
    assert bounds is not None and not bounds.in_target
    assert t[bounds.end] - t[bounds.onset] == pytest.approx(big_t * (1 - 2 * S_ON),
                                                            abs=2.5 * DT)


def test_the_end_is_in_the_target_not_where_the_hand_first_slows() -> None:
    """A -> V (0.1 m) in 5 s, a 1 s pause at V, V -> B (0.1 m) in 5 s: the speed drops to
    0 at V, outside B's 10 mm, so the movement goes on; it ends at the second reach's 5 %
    point (both peaks 1.875 * 0.1 / 5 = 37.5 mm/s): the second reach starts 6 s after the
    first, so from 5 S_ON into the first to 6 + 5 (1 - S_ON): 11 - 10 S_ON."""
    a, v, b = np.array([0.0, 0.0]), np.array([0.1, 0.0]), np.array([0.2, 0.0])
    x = np.vstack([hold(a, 0.3), min_jerk(a, v, 5.0)[:-1], hold(v, 1.0), min_jerk(v, b, 5.0),
                   hold(b, 1.0)])
    t = np.arange(x.shape[0]) * DT
    expected = 11.0 - 10 * S_ON
    assert m.movement_time(t, x, goal=b, goal_radius=0.01) == pytest.approx(expected,
                                                                           abs=2.5 * DT)


def test_the_tremor_free_speed_keeps_a_reach_and_drops_a_tremor() -> None:
    """A 10 s minimum-jerk reach (content below 1 Hz): the low-passed speed is the speed
    within 0.1 % of its peak. A 3 mm circle at 5 Hz about a point at rest (94 mm/s): below
    0.5 mm/s once 1 s from either end of the record (the filter passes 1 / (1 + 2.5^8) =
    0.07 % at 5 Hz)."""
    x = np.vstack([hold([0.0, 0.0], 1.0), min_jerk(np.zeros(2), np.array([0.2, 0.1]), 10.0),
                   hold([0.2, 0.1], 1.0)])
    t = np.arange(x.shape[0]) * DT
    v = m.speed_profile(t, x)
    assert np.max(np.abs(m.tremor_free_speed(t, x) - v)) < 1e-3 * v.max()
    t = np.arange(8001) * DT
    w = 2 * np.pi * 5.0 * t
    circle = 0.1 + 0.003 * np.column_stack([np.cos(w), np.sin(w)])
    assert m.speed_profile(t, circle).min() == pytest.approx(2 * np.pi * 5 * 0.003, rel=1e-3)
    inner = (t > 1.0) & (t < t[-1] - 1.0)
    assert m.tremor_free_speed(t, circle)[inner].max() < 0.0005


def test_movement_bounds_rejects_a_bad_radius_and_returns_none_at_rest() -> None:
    t = np.arange(100) * DT
    with pytest.raises(ValueError, match="goal_radius"):
        m.movement_bounds(t, np.zeros((100, 2)), [0.0, 0.0], 0.0)
    assert m.movement_bounds(t, np.zeros((100, 2)), [0.0, 0.0], 0.01) is None


def test_the_tremor_free_speed_on_a_jittered_clock_is_the_uniform_one() -> None:
    """The same 10 s reach sampled at 1 kHz with +-0.3 ms of jitter: resampled onto a
    uniform grid and back, its tremor-free speed is the reach's speed
    30 D s^2 (1 - s)^2 / T within 0.1 % of the peak (1.875 D / T)."""
    rng = np.random.default_rng(4)
    t = np.arange(12001) * DT + rng.uniform(-0.3e-3, 0.3e-3, 12001)
    t[0], t[-1] = 0.0, 12.0
    s = np.clip((t - 1.0) / 10.0, 0.0, 1.0)
    d = 0.2 * (10 * s**3 - 15 * s**4 + 6 * s**5)
    x = np.column_stack([0.6 * d, 0.8 * d])
    truth = 30 * 0.2 * s**2 * (1 - s) ** 2 / 10.0
    assert np.max(np.abs(m.tremor_free_speed(t, x) - truth)) < 1e-3 * 1.875 * 0.2 / 10.0


def test_a_movement_that_ends_where_it_begins_has_no_movement_time() -> None:
    """A hand that starts inside B, its peak speed at the first sample, and settles there:
    the movement ends at its onset, so there is no movement time (None, as SPARC and the
    reaching measures say), not 0 s."""
    from rlfd_cli.metrics import trajectory_metrics
    from rlfd_cli.metrics.segment import movement_bounds, movement_time

    t = np.arange(0.0, 3.0, 0.001)
    x = np.stack([0.003 * np.exp(-10.0 * t), np.zeros_like(t)], axis=1)
    goal = np.zeros(2)
    bounds = movement_bounds(t, x, goal, 0.01)
    assert bounds is not None and bounds.end <= bounds.onset
    assert movement_time(t, x, goal=goal) is None
    assert trajectory_metrics(t, x, start=x[0], goal=goal)["movement_time_s"] is None


def test_a_record_too_short_to_filter_is_judged_on_its_measured_speed() -> None:
    """A 50-sample (49 ms) record at a constant 0.1 m/s: mirrored whole into its padding
    the low-pass read a third of that speed; shorter than MIN_FILTERED_S it is not filtered."""
    from rlfd_cli.metrics.core import speed_profile
    from rlfd_cli.metrics.segment import MIN_FILTERED_S, tremor_free_speed

    t = np.arange(50) * 0.001
    x = np.stack([0.1 * t, np.zeros_like(t)], axis=1)
    assert t[-1] < MIN_FILTERED_S
    np.testing.assert_allclose(tremor_free_speed(t, x), speed_profile(t, x), rtol=1e-12)
    np.testing.assert_allclose(tremor_free_speed(t, x), 0.1, rtol=1e-9)

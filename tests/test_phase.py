"""The progress-indexed reference (control/phase.py) against hand-derived cases and bounds.

A straight mean path mu(t) = p0 + v t u at constant speed makes the phase law's fixed points
computable by hand: a hand held at mu(F t) moves F times the demonstrated pace, and the phase
must settle at rate F (within [r_min, r_max]) with the hand's steady lead tau_phase (F - 1)
of the feed-forward law; a hand that never moves leaves the phase at r_min until the lag band holds
it at t - band T. The measured hand drives the phase; the clock reference ignores it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rlfd_cli.control.phase import PHASE_LAW, PhaseLaw, band_ticks, phase_law, reference_attrs
from rlfd_cli.control.safety import SafetyLimits
from rlfd_cli.control.tnvic import TNVIC, control_table
from rlfd_cli.tickmath import ArrayOps
from sim_helpers import DT, K_MAX, make_schedule

V = 0.05  # m/s along the path
THETA = 0.4  # rad: the path's direction (not an axis)
U = np.array([math.cos(THETA), math.sin(THETA)])
P0 = np.array([0.1, 0.05])


def line_schedule(n: int = 4001, k_t=600.0, k_n=1500.0):
    t = np.arange(n) * DT
    return make_schedule(P0 + V * t[:, None] * U, THETA, k_t, k_n)


def limits(**kw) -> SafetyLimits:
    return SafetyLimits(k_max=K_MAX, **kw)


def progress_table(schedule, law: PhaseLaw = PHASE_LAW, **kw):
    return control_table(schedule, limits(**kw), law)


def drive_hand(ctrl: TNVIC, positions: np.ndarray) -> np.ndarray:
    """Step with the hand at ``positions`` (m, 2) m and no force; phase index per tick."""
    out = []
    for x1, x2 in positions.tolist():
        ctrl.step(x1, x2, 0.0, 0.0)
        out.append(ctrl.j)
    return np.array(out)


def test_a_hand_on_schedule_reads_the_clocks_ticks_and_commands_the_same():
    schedule = line_schedule()
    n = schedule.t.shape[0]
    clock = TNVIC(control_table(schedule, limits()), limits())
    progress = TNVIC(progress_table(schedule), limits())
    forces = np.random.default_rng(1).normal(0, 0.5, (n, 2))
    for i in range(n):
        # Hand exactly on mu(t): no lead, rate 1, index i; the push changes only e.
        x = schedule.mu[i]
        a = clock.step(*x, *forces[i])
        b = progress.step(*x, *forces[i])
        assert progress.j == i == clock.j
        assert a == b


@pytest.mark.parametrize("pace", [0.75, 1.3, 1.8])
def test_the_phase_settles_at_the_hands_pace_with_the_feed_forward_lag(pace):
    # Hand at mu(F t): lead a = v (F t - s) / v, s' = 1 + a / tau_phase -> s' = F with the
    # steady lead F t - s = tau_phase (F - 1) (hand-derived fixed point of the law).
    schedule = line_schedule(8001)
    law = PHASE_LAW
    ctrl = TNVIC(progress_table(schedule), limits())
    ticks = 3000
    t = np.arange(ticks) * DT
    hand = P0 + V * pace * t[:, None] * U
    j = drive_hand(ctrl, hand)
    rate = np.diff(j[1500:]).mean()
    assert rate == pytest.approx(pace, rel=2e-3)
    lead = pace * t[-1] - j[-1] * DT
    assert lead == pytest.approx(law.tau_phase * (pace - 1), abs=3e-3)


def test_rate_and_band_bounds_hold_for_a_hand_far_ahead_or_standing_still():
    schedule = line_schedule(4001)
    n = schedule.t.shape[0]
    band = band_ticks(PHASE_LAW, n)
    assert band == math.ceil(PHASE_LAW.band * (n - 1))
    # Far ahead (5x the pace): the phase runs at r_max until the lead band stops it.
    ctrl = TNVIC(progress_table(schedule), limits())
    t = np.arange(n) * DT
    j = drive_hand(ctrl, P0 + V * np.minimum(5 * t, t[-1])[:, None] * U)
    steps = np.diff(j)
    assert steps.max() <= math.ceil(PHASE_LAW.r_max) and steps.min() >= 0
    i = np.arange(1, n + 1) - 1
    assert np.all(j <= np.minimum(i + band, n - 1))
    assert j[600] - j[300] == pytest.approx(PHASE_LAW.r_max * 300, abs=1)  # saturated
    assert j[2000] - j[1500] == pytest.approx(500, abs=1)  # held at the band: the clock
    # Standing still at A: r_min, then held at the lag band (t - band T) by the clock.
    ctrl = TNVIC(progress_table(schedule), limits())
    m = 3000
    j = drive_hand(ctrl, np.tile(P0, (m, 1)))
    assert j[700] - j[200] == pytest.approx(PHASE_LAW.r_min * 500, abs=1)
    assert np.all(j >= np.arange(m) - band - 1)
    assert j[-1] == pytest.approx(m - 1 - band, abs=1)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), r_min=st.floats(0.0, 1.0), r_max=st.floats(1.0, 4.0),
       band=st.floats(0.0, 1.0))
def test_bounds_hold_for_any_hand_motion(seed, r_min, r_max, band):
    law = PhaseLaw(r_min=r_min, r_max=r_max, band=band)
    schedule = line_schedule(1500)
    n = schedule.t.shape[0]
    ctrl = TNVIC(progress_table(schedule, law), limits())
    rng = np.random.default_rng(seed)
    hand = P0 + np.cumsum(rng.normal(0, 2e-3, (2000, 2)), axis=0)
    s_prev = 0.0
    for i, (x1, x2) in enumerate(hand.tolist()):
        ctrl.step(x1, x2, 0.0, 0.0)
        s = ctrl._s  # the phase (ticks) the next tick reads
        top = n - 1
        assert s - s_prev <= r_max + 1e-9
        assert s - s_prev >= min(r_min, top - s_prev) - 1e-9 or s == top
        b = band_ticks(law, n)
        assert min(i + 1 - b, top) - 1e-9 <= s <= min(i + 1 + b, top) + 1e-9
        s_prev = s


def test_batch_progress_matches_each_run_alone():
    schedule = line_schedule(2000)
    table = progress_table(schedule)
    lim = limits()
    rng = np.random.default_rng(7)
    batch = 4
    hands = P0 + np.cumsum(rng.normal(V * DT, 3e-4, (2500, batch, 2)), axis=0)
    forces = rng.normal(0, 3.0, (2500, batch, 2))
    together = TNVIC(table, lim, ops=ArrayOps, batch=batch)
    alone = [TNVIC(table, lim) for _ in range(batch)]
    for i in range(2500):
        got = together.step(hands[i, :, 0], hands[i, :, 1], forces[i, :, 0], forces[i, :, 1])
        for b, ctrl in enumerate(alone):
            want = ctrl.step(hands[i, b, 0], hands[i, b, 1], forces[i, b, 0], forces[i, b, 1])
            assert together.j[b] == ctrl.j
            assert got[0][b] == pytest.approx(want[0], abs=1e-15)
            assert got[1][b] == pytest.approx(want[1], abs=1e-15)


def test_frame_stiffness_and_target_are_read_at_the_phase():
    # The progress controller must act exactly as the paper's clock controller would on the
    # schedule re-timed by its own phase: record the indices it read, build the schedule
    # mu[j_i], theta[j_i], k[j_i] tick by tick, run the clock controller on it with the
    # same forces: same deviation state and commands, tick by tick.
    n = 3001
    t = np.arange(n) * DT
    theta = 0.4 + 0.8 * t / t[-1]  # a turning path whose stiffness depends on the place
    step = V * DT * np.column_stack([np.cos(theta), np.sin(theta)])
    mu = P0 + np.vstack([[0.0, 0.0], np.cumsum(step[1:], axis=0)])
    schedule = make_schedule(mu, theta, np.linspace(200, 900, n), np.linspace(1500, 400, n))
    ctrl = TNVIC(progress_table(schedule), limits())
    rng = np.random.default_rng(3)
    m = 2000
    forces = rng.normal(0, 4.0, (m, 2))
    hand_index = np.minimum((1.6 * np.arange(m)).astype(int), n - 1)
    hands = mu[hand_index] + rng.normal(0, 1e-3, (m, 2))
    got, read = [], []
    for i in range(m):
        got.append((*ctrl.step(*hands[i], *forces[i])[:2], ctrl.e1, ctrl.e2))
        read.append(ctrl.j)
    read = np.array(read)
    assert read[-1] > 1.4 * m  # the phase ran well ahead of the clock
    retimed = make_schedule(mu[read], theta[read], schedule.k_t[read], schedule.k_n[read])
    clock = TNVIC(control_table(retimed, limits()), limits())
    want = [(*clock.step(0.0, 0.0, *forces[i])[:2], clock.e1, clock.e2) for i in range(m)]
    np.testing.assert_allclose(np.array(got), np.array(want), rtol=0, atol=1e-15)


def test_the_rise_limit_holds_in_real_time_at_every_admissible_pace():
    n = 4001
    k = np.where(np.arange(n) < 2500, 200.0, 1800.0)
    schedule = line_schedule(n, k_t=k, k_n=k)
    rise = 4000.0
    clock = control_table(schedule, limits(stiffness_rise_limit=rise))
    table = progress_table(schedule, stiffness_rise_limit=rise)
    # Over the phase the rise is rise / r_max, so at s' = r_max it is exactly the limit.
    slope = np.diff(table.k_n).max() / DT
    assert slope * PHASE_LAW.r_max == pytest.approx(rise, rel=1e-6)
    assert np.all(table.k_n >= schedule.k_n)  # never below the learnt stiffness
    assert np.all(table.k_n >= clock.k_n)  # rises earlier than on the clock
    event = next(e for e in table.events if e["kind"] == "stiffness_rise_limited")
    assert event["phase_rate_max"] == PHASE_LAW.r_max


def test_reference_names_and_attrs():
    assert phase_law("clock") is None
    assert phase_law("progress") == PHASE_LAW
    with pytest.raises(ValueError):
        phase_law("wall")
    assert reference_attrs(None) == {"kind": "clock"}
    attrs = reference_attrs(PHASE_LAW)
    assert attrs["kind"] == "progress" and attrs["r_max"] == PHASE_LAW.r_max
    for bad in ({"r_min": 1.2}, {"r_max": 0.9}, {"band": -0.1}, {"tau_phase": 0.0},
                {"v_floor": math.nan}):
        with pytest.raises(ValueError):
            replace(PHASE_LAW, **bad)


def test_path_distance_matches_brute_force_on_a_dense_curve():
    from rlfd_cli.polyline import path_distance

    t = np.linspace(0.0, 1.0, 11001)
    mu = np.column_stack([0.2 * np.cos(3 * t), 0.1 * np.sin(5 * t)])
    rng = np.random.default_rng(2)
    x1 = rng.uniform(-0.25, 0.25, (40, 30))
    x2 = rng.uniform(-0.15, 0.15, (40, 30))
    x1[3, 4] = np.nan
    got = path_distance(x1, x2, mu)
    brute = np.min(np.hypot(x1[..., None] - mu[:, 0], x2[..., None] - mu[:, 1]), axis=-1)
    assert np.isnan(got[3, 4])
    ok = ~np.isnan(brute)
    # the 25 ms polyline's chords sit within their sagitta (< 0.1 mm here) of the curve,
    # on either side of it
    np.testing.assert_allclose(got[ok], brute[ok], atol=1e-4)

"""The simulated robot, the simulated people and the closed loop (with an ideal fake robot).

Expected values come from closed forms of the robot's per-axis model (mass, viscous and
Coulomb friction, PID, first-order force-sensor filter) and from hand-derived stopping ticks.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rlfd_cli.control.safety import (
    STOP_FORCE_MISSING,
    STOP_FORCE_TRIP,
    STOP_NONE,
    STOP_OUTSIDE_WORKSPACE,
)
from rlfd_cli.files.task import load_task
from rlfd_cli.geometry import evaluate_path
from rlfd_cli.sim.closed_loop import record_transparent, run_assisted, run_assisted_batch
from rlfd_cli.sim.people import (
    ConstantForce,
    DemonstrationStyle,
    ImpedanceHand,
    demonstration_plan,
    hermite_path,
    via_points,
)
from rlfd_cli.sim.robot import RobotParameters, SimulatedRobot, sensor_noise
from rlfd_cli.sim.scenarios import simulate_demonstration, simulate_unassisted
from rlfd_cli.tickmath import ArrayOps
from sim_helpers import (
    DT,
    SAMPLE_TASK,
    TAU,
    FakeRobot,
    controller,
    limits,
    make_schedule,
    still_schedule,
)

ROBOT = RobotParameters()
START = (0.1, 0.1)


@pytest.fixture(scope="module")
def task():
    return load_task(SAMPLE_TASK).task


def quiet_robot(force=(0.0, 0.0), n: int = 4000, params: RobotParameters = ROBOT,
                start=START) -> SimulatedRobot:
    """A robot without sensor noise, pushed by a constant force (N)."""
    zeros = [0.0] * n
    person = ConstantForce([float(force[0])] * n, [float(force[1])] * n)
    return SimulatedRobot(params, person, start, (zeros, zeros))


def run_ticks(robot: SimulatedRobot, n: int) -> np.ndarray:
    """Tick n times; rows (x1, x2, v1, v2, fs1, fs2) after each tick."""
    rows = []
    for _ in range(n):
        robot.tick()
        rows.append((robot.x1, robot.x2, robot.v1, robot.v2, robot.fs1, robot.fs2))
    return np.array(rows)


# -- 7. the simulated robot -------------------------------------------------------------------
def test_pid_settles_a_commanded_step_without_steady_error():
    robot = quiet_robot()
    robot.command(START[0] + 0.001, START[1])
    rows = run_ticks(robot, 1500)
    assert abs(rows[-1, 0] - (START[0] + 0.001)) < 1e-8
    assert abs(rows[-1, 2]) < 1e-6
    assert np.all(rows[:, 1] == START[1])  # the other axis is untouched
    # It actually moved there (a robot that ignores commands fails above; one that jumps too).
    assert rows[0, 0] < START[0] + 1e-4


def test_pid_integrator_removes_steady_error_under_a_constant_push():
    force = (5.0, -3.0)
    robot = quiet_robot(force)
    robot.command(*START)
    rows = run_ticks(robot, 2000)
    np.testing.assert_allclose(rows[-1, :2], START, rtol=0, atol=1e-8)
    # Without the integrator the spring alone leaves the closed-form error F / kp.
    robot = quiet_robot(force, params=replace(ROBOT, ki=0.0))
    robot.command(*START)
    rows = run_ticks(robot, 2000)
    np.testing.assert_allclose(rows[-1, :2] - START, np.array(force) / ROBOT.kp, rtol=1e-6)


def test_transparent_mode_accelerates_as_force_minus_coulomb_over_mass():
    force = 5.0
    params = replace(ROBOT, viscous=0.0)
    robot = quiet_robot((force, 0.0), params=params)
    robot.release()
    rows = run_ticks(robot, 300)
    v = rows[:, 2]
    a = np.diff(v) / DT
    # The handle's position integrates that velocity (semi-implicit Euler).
    np.testing.assert_allclose(np.diff(rows[:, 0]) / DT, v[1:], rtol=1e-6)
    # Once |v| >> coulomb_speed (5 mm/s; here after ~10 ms) tanh = 1: a = (F - C) / m.
    expected = (force - params.coulomb) / params.mass
    np.testing.assert_allclose(a[50:], expected, rtol=1e-6)
    # At rest the smoothed Coulomb term is zero: the first tick accelerates at F / m.
    assert v[0] / DT == pytest.approx(force / params.mass, rel=1e-9)
    # Velocity after t: integral of a, within the few ms of tanh onset.
    t_end = 300 * DT
    assert v[-1] == pytest.approx(expected * t_end, rel=0.02)


def test_transparent_mode_with_viscous_friction_matches_first_order_velocity():
    force = 5.0
    robot = quiet_robot((force, 0.0))
    robot.release()
    rows = run_ticks(robot, 2000)
    v = rows[:, 2]
    p = ROBOT
    # a = (F - C - b v) / m where tanh is saturated.
    a = np.diff(v) / DT
    fast = v[:-1] > 20 * p.coulomb_speed
    np.testing.assert_allclose(a[fast], (force - p.coulomb - p.viscous * v[:-1][fast]) / p.mass,
                               rtol=1e-4, atol=1e-9)
    # Terminal velocity (F - C) / b = 1 m/s, approached with time constant m / b = 0.375 s.
    t = np.arange(1, 2001) * DT
    closed = (force - p.coulomb) / p.viscous * -np.expm1(-p.viscous * t / p.mass)
    assert np.max(np.abs(v[200:] - closed[200:])) < 0.01


def test_sensor_low_pass_reaches_63_percent_after_one_time_constant():
    for cutoff in (40.0, 5.0):
        params = replace(ROBOT, sensor_cutoff_hz=cutoff)
        robot = quiet_robot((4.0, -2.0), params=params)
        rows = run_ticks(robot, 200)
        k = np.arange(1, 201)
        closed = -np.expm1(-2 * math.pi * cutoff * k * DT)  # exact for a held force
        np.testing.assert_allclose(rows[:, 4], 4.0 * closed, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(rows[:, 5], -2.0 * closed, rtol=1e-12, atol=1e-14)
        tau_f = 1.0 / (2 * math.pi * cutoff)
        before, after = math.floor(tau_f / DT), math.ceil(tau_f / DT)
        share = 1 - math.exp(-1)
        assert rows[before - 1, 4] / 4.0 < share < rows[after - 1, 4] / 4.0


def test_sensor_noise_is_filtered_white_noise_of_the_documented_std():
    n = 20_000
    rng = np.random.default_rng(9)
    noise = sensor_noise(rng, n, ROBOT.sensor_noise)
    assert noise[0].shape == noise[1].shape == (n,)
    person = ConstantForce([2.0] * n, [0.0] * n)
    robot = SimulatedRobot(ROBOT, person, START, noise)
    robot.release()
    rows = run_ticks(robot, n)
    beta = 1 - math.exp(-2 * math.pi * ROBOT.sensor_cutoff_hz * DT)
    expected = ROBOT.sensor_noise * math.sqrt(beta / (2 - beta))
    assert np.std(rows[1000:, 4] - 2.0) == pytest.approx(expected, rel=0.1)
    assert np.mean(rows[1000:, 4]) == pytest.approx(2.0, abs=0.005)


def test_stop_holds_the_handle_and_ignores_further_commands():
    robot = quiet_robot((4.0, 0.0))
    robot.command(0.12, 0.1)
    run_ticks(robot, 30)  # moving
    where = (robot.x1, robot.x2)
    robot.stop()
    robot.command(0.3, 0.3)
    robot.release()
    rows = run_ticks(robot, 2000)
    assert robot.engaged and robot.stopped
    np.testing.assert_allclose(rows[-1, :2], where, rtol=0, atol=1e-8)


def test_batch_robot_equals_scalar_robots():
    n, batch = 300, 3
    rng = np.random.default_rng(3)
    forces = rng.normal(0, 3, (n, batch, 2))
    draws = [sensor_noise(rng, n, 0.05) for _ in range(batch)]
    noise = tuple(np.stack([d[a] for d in draws], axis=1) for a in (0, 1))
    cmd = np.array([0.102, 0.099, 0.1])
    people = ConstantForce(forces[..., 0], forces[..., 1])
    big = SimulatedRobot(ROBOT, people, (np.full(batch, 0.1), np.full(batch, 0.1)), noise,
                         ops=ArrayOps)
    big.command(cmd, np.full(batch, 0.1))
    rows_b = []
    for _ in range(n):
        big.tick()
        rows_b.append(np.stack([big.x1, big.x2, big.fs1]))
    rows_b = np.array(rows_b)  # (n, 3, batch)
    for b in range(batch):
        one = SimulatedRobot(ROBOT, ConstantForce(forces[:, b, 0].tolist(),
                                                  forces[:, b, 1].tolist()),
                             START, (noise[0][:, b].tolist(), noise[1][:, b].tolist()))
        one.command(cmd[b], 0.1)
        rows = []
        for _ in range(n):
            one.tick()
            rows.append((one.x1, one.x2, one.fs1))
        np.testing.assert_allclose(rows_b[:, :, b], np.array(rows), rtol=0, atol=1e-13)


def test_record_transparent_logs_before_each_tick():
    robot = quiet_robot((1.0, 0.0))
    log = record_transparent(robot, 50)
    assert log.position.shape == (50, 2) and log.force.shape == (50, 2)
    np.testing.assert_allclose(log.t, np.arange(50) * DT)
    assert tuple(log.position[0]) == START  # the first sample is the start
    assert log.force[0, 0] == 0.0  # and the sensor has not seen the force yet


def test_impedance_hand_force_is_limited():
    n = 5
    plan = ([1.0] * n, [0.0] * n, [0.0] * n, [0.0] * n)
    hand = ImpedanceHand(plan, ([0.0] * n, [0.0] * n), 300.0, 0.0, force_limit=10.0)
    f1, f2 = hand.force(0, 0.0, 0.0, 0.0, 0.0)
    assert math.hypot(f1, f2) == pytest.approx(10.0)
    assert f1 > 0
    f1, f2 = hand.force(99, 0.99, 0.0, 0.0, 0.0)  # after the plan: its end is held
    assert (f1, f2) == pytest.approx((3.0, 0.0))


# -- 5. protective stops through run_assisted and run_assisted_batch --------------------------
TRIP = 25.0
WORKSPACE = ((0.0, 0.2), (0.0, 0.3))
TARGET = (0.195, 0.1)  # 5 mm inside the workspace's x1 edge
N = 400
K = 1000.0


def stop_limits():
    return limits(force_trip=TRIP, workspace=WORKSPACE)


def push_out_tick() -> int:
    """Tick at which a held 10 N push along +x1 (k = 1000, so g = 10 mm) takes the command
    past x1 = 0.2: first i with 0.195 + 0.01 (1 - exp(-(i + 1) dt / tau)) > 0.2."""
    return math.ceil(TAU * math.log(2) / DT) - 1


def batch_forces() -> np.ndarray:
    f = np.zeros((N, 4, 2))
    f[20, 0] = (30.0, 0.0)  # run 0: trip at tick 20
    f[35, 1] = (1.0, np.nan)  # run 1: missing sample at tick 35
    f[:, 2] = (10.0, 0.0)  # run 2: pushed out of the workspace
    rng = np.random.default_rng(0)
    f[:, 3] = rng.normal(0, 0.5, (N, 2)) + np.array([-2.0, 0.0])  # run 3: no stop
    return f


def scalar_run(forces: np.ndarray):
    robot = FakeRobot(forces, TARGET)
    ctrl = controller(still_schedule(N, TARGET, theta=0.4, k_t=K, k_n=K), stop_limits())
    return robot, run_assisted(robot, ctrl, N)


EXPECTED = [(20, STOP_FORCE_TRIP, (30.0, 0.0)), (35, STOP_FORCE_MISSING, (1.0, math.nan)),
            (push_out_tick(), STOP_OUTSIDE_WORKSPACE, (10.0, 0.0)), (N, STOP_NONE, None)]


def test_push_out_tick_is_not_borderline():
    i = push_out_tick()
    x = [TARGET[0] + 0.01 * -math.expm1(-(j + 1) * DT / TAU) for j in (i - 1, i)]
    assert x[0] < 0.2 - 1e-7 < 0.2 + 1e-7 < x[1]


@pytest.mark.parametrize("run", range(4))
def test_protective_stop_ends_scalar_run_at_that_tick(run):
    robot, log = scalar_run(batch_forces()[:, run])
    tick, reason, force = EXPECTED[run]
    assert log.stop_reason == reason
    assert log.t.shape == (tick,) and log.position.shape == (tick, 2)
    assert log.command.shape == log.force.shape == log.e.shape == (tick, 2)
    np.testing.assert_allclose(log.t, np.arange(tick) * DT)
    assert len(robot.commands) == robot.ticks == tick  # nothing commanded at the stop tick
    if reason == STOP_NONE:
        assert robot.stops == 0 and log.stop_time is None and log.stop_force is None
    else:
        assert robot.stops == 1
        assert log.stop_time == pytest.approx(tick * DT)
        np.testing.assert_array_equal(log.stop_force, force)  # NaN compares equal here
    # Everything logged passed the checks.
    assert np.all(np.hypot(log.force[:, 0], log.force[:, 1]) <= TRIP)
    assert np.all((log.command >= [0.0, 0.0]) & (log.command <= [0.2, 0.3]))


def test_force_exactly_at_trip_level_does_not_stop():
    f = np.zeros((N, 2))
    f[10] = (15.0, 20.0)  # |F| = 25 exactly
    _, log = scalar_run(f)
    assert log.stop_reason == STOP_NONE and log.t.shape == (N,)


def test_target_leaving_the_workspace_stops_the_run():
    """No force; the target walks out along x1 at 0.1 m/s from 0.19: out after 100 ticks."""
    t = np.arange(N) * DT
    mu = np.column_stack([0.19 + 0.1 * t, np.full(N, 0.1)])
    ctrl = controller(make_schedule(mu, 0.0, K, K), stop_limits())
    robot = FakeRobot(np.zeros((N, 2)), mu[0])
    log = run_assisted(robot, ctrl, N)
    first_out = int(np.flatnonzero(mu[:, 0] > 0.2 + 1e-12)[0])
    assert first_out == 101
    assert log.stop_reason == STOP_OUTSIDE_WORKSPACE
    assert log.t.shape == (first_out,)
    assert log.stop_force == (0.0, 0.0)


def test_batch_runs_stop_at_their_own_ticks_for_their_own_reasons():
    forces = batch_forces()
    robot = FakeRobot(forces, TARGET)
    sched = still_schedule(N, TARGET, theta=0.4, k_t=K, k_n=K)
    logs = run_assisted_batch(robot, controller(sched, stop_limits(), batch=4), N, 4)
    assert len(logs) == 4
    for run, log in enumerate(logs):
        tick, reason, force = EXPECTED[run]
        assert log.stop_reason == reason, run
        assert log.t.shape == (tick,), run
        if reason == STOP_NONE:
            assert log.stop_time is None and log.stop_force is None
        else:
            assert log.stop_time == pytest.approx(tick * DT)
            np.testing.assert_array_equal(log.stop_force, force)
        # The same run alone through the scalar loop gives the same log.
        _, alone = scalar_run(forces[:, run])
        for key in ("t", "position", "command", "force", "e"):
            np.testing.assert_allclose(getattr(log, key), getattr(alone, key), rtol=0,
                                       atol=1e-15, err_msg=f"run {run} {key}")


def test_lean_batch_loop_logs_the_same_positions_and_holds_after_a_stop():
    # run_paths_batch (rlfd check) against run_assisted_batch on the same runs: the same
    # positions and states up to each stop, the stopping tick's reading too, then held.
    from rlfd_cli.sim.closed_loop import run_paths_batch

    forces = batch_forces()
    sched = still_schedule(N, TARGET, theta=0.4, k_t=K, k_n=K)
    full = run_assisted_batch(FakeRobot(forces, TARGET),
                              controller(sched, stop_limits(), batch=4), N, 4)
    lean = run_paths_batch(FakeRobot(forces, TARGET), controller(sched, stop_limits(), batch=4),
                           N, 4)
    assert lean.reasons == [log.stop_reason for log in full]
    for run, log in enumerate(full):
        n = log.t.shape[0]
        logged = lean.stop_tick[run]
        assert logged == (n if log.stop_reason == STOP_NONE else n + 1)
        np.testing.assert_array_equal(lean.x1[:n, run], log.position[:, 0])
        np.testing.assert_array_equal(lean.state["e2"][:n, run], log.e[:, 1])
        assert np.all(lean.x1[logged - 1:, run] == lean.x1[logged - 1, run])  # held


def test_batch_loop_ends_early_when_every_run_has_stopped():
    forces = np.zeros((N, 2, 2))
    forces[5:, 0] = (40.0, 0.0)
    forces[9:, 1] = (0.0, np.nan)
    robot = FakeRobot(forces, TARGET)
    sched = still_schedule(N, TARGET, k_t=K, k_n=K)
    logs = run_assisted_batch(robot, controller(sched, stop_limits(), batch=2), N, 2)
    assert [log.t.shape[0] for log in logs] == [5, 9]
    assert [log.stop_reason for log in logs] == [STOP_FORCE_TRIP, STOP_FORCE_MISSING]
    assert robot.reads == 10  # stopped reading after tick 9


# -- 8. the simulated people on the sample task -----------------------------------------------
@pytest.mark.parametrize(("seed", "index"), [(0, 0), (1, 2), (7, 4)])
def test_simulated_demonstration_passes_both_gaps_and_reaches_b(task, seed, index):
    log = simulate_demonstration(task, seed, index)
    outcome = evaluate_path(log.position, task)
    assert outcome.collisions == 0
    assert outcome.passed == {"C": True, "D": True}
    assert outcome.passed_in_order
    assert outcome.goal_reached
    assert outcome.success
    hold = DemonstrationStyle().goal_hold  # they rest at B before the recording stops
    assert log.t[-1] - hold == pytest.approx(task.movement_time, rel=0.1)
    assert np.ptp(log.position[-int(hold / 2e-3):], axis=0).max() < 2e-3  # at rest
    np.testing.assert_allclose(log.position[0], task.start, atol=0.002)


@pytest.mark.parametrize(("seed", "index"), [(0, 0), (1, 1), (5, 3)])
def test_patient_alone_misses_b_or_collides(task, seed, index):
    log = simulate_unassisted(task, 10.0, seed, index)
    outcome = evaluate_path(log.position, task)
    assert not outcome.success
    assert (not outcome.goal_reached) or outcome.collisions > 0
    # Aiming at the decoy B': ends nearer B' than B.
    end = log.position[-1]
    assert np.linalg.norm(end - task.decoy_array) < np.linalg.norm(end - task.goal_array)


def gap_and_wide_speeds(task, style, seed):
    _, pos, vel = demonstration_plan(task, style, np.random.default_rng(seed))
    speed = np.linalg.norm(vel, axis=1)
    dist = [np.linalg.norm(pos - gap.centre_array, axis=1) for gap in task.gaps]
    near = [speed[d < 0.010].mean() for d in dist]
    ends = [np.linalg.norm(pos - p, axis=1) for p in (task.start_array, task.goal_array)]
    wide = np.all([d > 0.040 for d in dist + ends], axis=0)
    assert wide.sum() > 1000
    return near, speed[wide].mean()


def test_hermite_path_passes_knots_with_matching_velocity_and_headings():
    knot_t = np.array([0.0, 0.4, 1.0, 1.5])
    knot_p = np.array([[0.0, 0.0], [0.05, 0.02], [0.08, 0.08], [0.1, 0.1]])
    heading = np.zeros((4, 2))
    heading[2] = (0.0, 1.0)
    t = np.arange(1501) * DT
    pos, vel = hermite_path(knot_t, knot_p, t, heading)
    for tk, pk in zip(knot_t, knot_p, strict=True):
        np.testing.assert_allclose(pos[round(tk / DT)], pk, atol=1e-12)
    np.testing.assert_allclose(vel[[0, -1]], 0.0, atol=1e-12)  # at rest at both ends
    central = (pos[2:] - pos[:-2]) / (2 * DT)
    away = np.ones(t.size - 2, dtype=bool)  # the acceleration jumps at the knots
    for tk in knot_t:
        away[max(round(tk / DT) - 2, 0):round(tk / DT) + 1] = False
    np.testing.assert_allclose(vel[1:-1][away], central[away], rtol=0, atol=1e-5)
    v = vel[1000]
    assert abs(v[0]) < 1e-12 and v[1] > 0  # the fixed heading at knot 2
    # Catmull-Rom speed kept: |(p3 - p1) / (t3 - t1)|.
    assert np.linalg.norm(v) == pytest.approx(
        np.linalg.norm((knot_p[3] - knot_p[1]) / (knot_t[3] - knot_t[1])), rel=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_demonstration_plan_is_slower_through_gaps(task, seed):
    near, wide = gap_and_wide_speeds(task, DemonstrationStyle(), seed)
    # gap_speed_factor 0.5: about half the speed; allow a lot of slack.
    for name, speed in zip(("C", "D"), near, strict=True):
        assert speed < 0.8 * wide, (name, speed, wide)


def test_via_points_slow_segments_are_the_ones_through_each_opening(task):
    style = DemonstrationStyle()
    points, _, heading, slow = via_points(task, style)
    assert slow.shape == (points.shape[0] - 1,)
    for gap in task.gaps:
        k = int(np.argmin(np.linalg.norm(points - gap.centre_array, axis=1)))
        np.testing.assert_allclose(points[k], gap.centre_array)
        assert np.linalg.norm(heading[k]) == pytest.approx(1.0)
        # Segments k-1 (approach -> centre) and k (centre -> exit) cross the opening.
        assert slow[k - 1] and slow[k], (gap.name, slow)
        # The wide stretch before the approach point is not slow.
        assert not slow[k - 2], (gap.name, slow)

"""An assisted run starts where the patient's hand is, never at mu(0): the first command is
the measured handle position, the offset relaxes by eqs 4-5 (with tau), and no start-up
step exceeds the speed limit, measured from the handle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlfd_cli.control.tnvic import control_table
from rlfd_cli.files.task import load_task
from rlfd_cli.sim.closed_loop import run_assisted, run_assisted_batch
from rlfd_cli.sim.people import DemonstrationStyle
from rlfd_cli.sim.scenarios import run_rng, simulate_assisted, start_position
from sim_helpers import DT, TAU, FakeRobot, controller, limits, still_schedule

TASK = load_task("sample_data/task_two_gaps.yaml").task
N = 600
MU = (0.10, 0.10)
HANDLE = (0.104, 0.097)  # 5 mm from mu(0)


def test_first_command_is_the_handle_and_the_offset_relaxes_with_tau():
    # No push: eqs 4-5 with the initial deviation x(0) - mu(0) give
    # command_i = mu + (x(0) - mu(0)) exp(-i T / tau) exactly.
    robot = FakeRobot(np.zeros((N, 2)), HANDLE)
    log = run_assisted(robot, controller(still_schedule(N, MU)), N)
    offset = np.subtract(HANDLE, MU)
    expected = np.asarray(MU) + offset * np.exp(-np.arange(N) * DT / TAU)[:, None]
    np.testing.assert_allclose(log.command, expected, rtol=0, atol=1e-15)
    assert tuple(log.command[0]) == pytest.approx(HANDLE, abs=1e-15)
    step = np.linalg.norm(np.diff(np.vstack([HANDLE, log.command]), axis=0), axis=1)
    assert step.max() <= np.linalg.norm(offset) * (1 - math.exp(-DT / TAU)) * (1 + 1e-9)


def test_batch_runs_start_at_their_own_handles():
    robot = FakeRobot(np.zeros((N, 2, 2)), HANDLE)
    robot.x1 = np.array([HANDLE[0], MU[0]])
    robot.x2 = np.array([HANDLE[1], MU[1]])
    logs = run_assisted_batch(robot, controller(still_schedule(N, MU), batch=2), N, 2)
    np.testing.assert_allclose(logs[0].command[0], HANDLE, atol=1e-15)
    np.testing.assert_allclose(logs[1].command, np.tile(MU, (N, 1)), atol=1e-15)


def test_a_far_handle_is_reached_no_faster_than_the_speed_limit():
    # 5 cm from mu(0) with a 0.01 m/s limit: every step from the handle on is <= 10 um.
    far = (0.15, 0.10)
    lim = limits(max_speed=0.01)
    robot = FakeRobot(np.zeros((N, 2)), far)
    log = run_assisted(robot, controller(still_schedule(N, MU), lim), N)
    step = np.linalg.norm(np.diff(np.vstack([far, log.command]), axis=0), axis=1)
    assert step.max() <= 0.01 * DT * (1 + 1e-12)
    assert tuple(log.command[0]) == pytest.approx(far, abs=1e-15)  # the handle itself
    # ... then eqs 4-5 would pull 50 mm x (1 - exp(-T/tau)) = 0.33 mm per tick: limited.
    assert step[1] == pytest.approx(0.01 * DT, rel=1e-9)


def test_simulated_patient_starts_at_a_with_the_demonstrations_start_spread():
    offsets = np.array([np.subtract(start_position(TASK, run_rng(1, i)), TASK.start)
                        for i in range(400)])
    spread = DemonstrationStyle().start_spread
    assert offsets.std(axis=0) == pytest.approx([spread, spread], rel=0.15)
    assert np.abs(offsets.mean(axis=0)).max() < 3 * spread / np.sqrt(400) * 2


@pytest.mark.parametrize("side_by_side", [False, True])
def test_simulated_assisted_run_starts_at_the_hand_not_at_mu0(side_by_side):
    # A schedule whose mu(0) is 5 mm off A (as the old GMR mean was): the handle starts at
    # A (+ spread), the first command is the handle, start-up steps stay <= 0.5 mm per tick.
    n = 3000
    mu0 = np.asarray(TASK.start) + np.array([0.005, 0.0])
    sched = still_schedule(n, tuple(mu0), k_t=800.0, k_n=800.0)
    lim = limits(workspace=((-1.0, 1.0), (-1.0, 1.0)))
    logs = simulate_assisted(control_table(sched, lim), lim, TASK, 10.0, 5, [0, 1],
                             side_by_side=side_by_side)
    spread = DemonstrationStyle().start_spread
    for log in logs:
        off_a = np.linalg.norm(log.position[0] - np.asarray(TASK.start))
        assert 0 < off_a < 5 * spread
        # The simulated sensor reads 0 N at tick 0, so the first command is exactly the hand.
        np.testing.assert_allclose(log.command[0], log.position[0], atol=1e-12)
        assert np.linalg.norm(log.position[0] - mu0) > 0.003
        step = np.linalg.norm(np.diff(log.command[:500], axis=0), axis=1)
        assert step.max() <= 0.0005

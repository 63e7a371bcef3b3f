"""The closed loop measured on the simulated robot's *position* (what a patient feels), not
on the controller's own state xi.

A stationary target mu and a constant push F on the handle: the controller commands
mu + K^-1 F_TN (eqs 4-5, steady state), the robot's PID tracks it, and the person's force
acts on the handle's mass directly. The measured handle position must then deviate from mu
by F_T / k_t along the tangent and F_N / k_n along the normal. Tolerance, stated: 1% of the
expected deviation plus 20 um (sensor noise 0.05 N over k >= 300 N/m is < 0.17 mm rms per
sample, averaged over 500 samples of a 40 Hz-filtered signal; the PID's integral removes the
steady tracking error).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlfd_cli.control.tnvic import TNVIC, control_table
from rlfd_cli.sim.closed_loop import run_assisted
from rlfd_cli.sim.people import ConstantForce
from rlfd_cli.sim.robot import RobotParameters, SimulatedRobot, sensor_noise
from sim_helpers import F_MAX, K_MAX, limits, rot, still_schedule

POINT = (0.20, 0.15)
N_TICKS = 3000  # 3 s = 20 tau: the first-order approach is settled to exp(-20)


def measured_deviation(theta: float, k_t: float, k_n: float, force: np.ndarray,
                       seed: int = 0, onset: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Robot positions (n, 2) in the TN frame relative to mu for a constant world force."""
    schedule = still_schedule(N_TICKS, POINT, theta=theta, k_t=k_t, k_n=k_n)
    lim = limits(K_MAX, force_trip=5 * F_MAX)
    table = control_table(schedule, lim)
    f = np.zeros((N_TICKS, 2))
    f[onset:] = force
    params = RobotParameters()
    noise = sensor_noise(np.random.default_rng(seed), N_TICKS, params.sensor_noise)
    robot = SimulatedRobot(params, ConstantForce(f[:, 0].tolist(), f[:, 1].tolist()), POINT,
                           (noise[0].tolist(), noise[1].tolist()))
    log = run_assisted(robot, TNVIC(table, lim), N_TICKS)
    assert log.stop_reason == "none"
    tn = (log.position - np.asarray(POINT)) @ rot(theta).T
    return tn, log.e @ rot(theta).T


@pytest.mark.parametrize(("k_t", "k_n"), [(300.0, 1800.0), (800.0, 800.0), (1500.0, 450.0)])
@pytest.mark.parametrize("angle_deg", [0.0, 60.0, 135.0, 250.0])
def test_steady_deviation_on_the_robot_is_f_over_k(k_t: float, k_n: float,
                                                   angle_deg: float) -> None:
    theta = 0.4
    magnitude = 8.0
    phi = math.radians(angle_deg)
    force = magnitude * np.array([math.cos(phi), math.sin(phi)])  # world frame
    tn, _ = measured_deviation(theta, k_t, k_n, force)
    f_t, f_n = rot(theta) @ force
    expected = np.array([f_t / k_t, f_n / k_n])
    steady = tn[-500:].mean(axis=0)  # the last 0.5 s, robot at rest
    assert np.all(np.abs(steady - expected) <= 0.01 * np.abs(expected) + 2e-5), (steady,
                                                                              expected)


@pytest.mark.parametrize("angle_deg", np.arange(0.0, 360.0, 22.5).tolist())
def test_a_full_push_in_any_direction_stays_within_3_sigma_on_the_robot(angle_deg: float):
    # Eq. 8 with k < k_max: k = f_max / (3 sigma), so a push of f_max deviates at most 3 sigma
    # along each axis. Measured over the whole run (transient included) on the robot position,
    # with a step push at t = 0.2 s (the hardest onset: the robot at rest, the force jumps).
    theta = -0.7
    sigma_t, sigma_n = 0.008, 0.003  # m -> k_t = 417 N/m, k_n = 1111 N/m, both < k_max
    k_t, k_n = F_MAX / (3 * sigma_t), F_MAX / (3 * sigma_n)
    assert max(k_t, k_n) < K_MAX
    phi = math.radians(angle_deg)
    force = F_MAX * np.array([math.cos(phi), math.sin(phi)])
    tn, _ = measured_deviation(theta, k_t, k_n, force, seed=int(angle_deg), onset=200)
    peak = np.abs(tn).max(axis=0)
    # Tolerance: 2% of 3 sigma for the PID's transient and the sensor noise.
    assert peak[0] <= 3 * sigma_t * 1.02
    assert peak[1] <= 3 * sigma_n * 1.02
    # And the bound is reached (to 2%) on the axis the push is along: it is tight, not loose.
    f_t, f_n = rot(theta) @ force
    if abs(f_t) > 0.99 * F_MAX:
        assert peak[0] >= 3 * sigma_t * 0.98
    if abs(f_n) > 0.99 * F_MAX:
        assert peak[1] >= 3 * sigma_n * 0.98


def test_the_robot_and_the_controller_state_agree_at_rest() -> None:
    # The measured deviation and the controller's xi differ in transients (the robot's mass
    # and PID) but coincide at rest: the test above measures the robot, not xi.
    tn, xi = measured_deviation(0.2, 600.0, 1200.0, np.array([3.0, -5.0]))
    np.testing.assert_allclose(tn[-200:].mean(axis=0), xi[-200:].mean(axis=0), atol=2e-5)
    assert np.abs(tn[:300] - xi[:300]).max() > 1e-5  # the transient is not the same signal

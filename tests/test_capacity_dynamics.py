"""The capacity margin's physics: no dynamic overshoot to add, and the learnt path's offset.

* The peak deflection of a damped spring (mass m, stiffness k, damping c = tau k) under a
  step force F is F/k (1 + exp(-pi zeta / sqrt(1 - zeta^2))) for zeta = c / (2 sqrt(k m)) < 1,
  F/k for zeta >= 1: checked here against a finely integrated spring-damper.
* The handle of the simulated robot under the TNVIC does not behave like that spring-damper:
  the rendered impedance is first order (c xi' + k xi = F), so a step push deflects it to
  F/k without overshoot even where the robot's mass would give zeta < 1, and a square or
  sine push of amplitude F never takes it beyond F/k (the bound in
  :func:`rlfd_cli.control.tuning.capacity_margins`). Measured on the robot's position.
* The margin counts the learnt mean path's offset from the opening's centre, against a
  hand computation on a straight path through gap D.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from rlfd_cli.control.energy import make_controller
from rlfd_cli.control.safety import SafetyLimits
from rlfd_cli.control.tnvic import ControlTable
from rlfd_cli.control.tuning import capacity_margins, capacity_problems, crossing_offsets
from rlfd_cli.files.task import load_task
from rlfd_cli.model.schedule import Schedule
from rlfd_cli.robot.loop import run_paths_batch
from rlfd_cli.sim.people import ConstantForce
from rlfd_cli.sim.robot import RobotParameters, simulated_robot
from rlfd_cli.tickmath import ArrayOps

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "sample_data" / "task_two_gaps.yaml"
TAU = 0.15  # s, the paper's damping time constant (profiles/paper.yaml)
F = 10.0  # N


def spring_damper_peak_ratio(zeta: float) -> float:
    """Closed form: peak / static deflection of a damped spring under a step force."""
    if zeta >= 1.0:
        return 1.0
    return 1.0 + math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))


def integrated_spring_damper_peak(m: float, k: float, c: float, t_end: float = 5.0,
                                  dt: float = 1e-5) -> float:
    """Peak of m x'' + c x' + k x = 1 from rest (semi-implicit Euler, fine step), times k."""
    x = v = peak = 0.0
    for _ in range(int(t_end / dt)):
        v += (1.0 - c * v - k * x) / m * dt
        x += v * dt
        peak = max(peak, x)
    return peak * k


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.8, 1.0, 2.6])
def test_step_peak_closed_form_against_an_integrated_spring_damper(zeta):
    m, k = 1.5, 1000.0
    c = 2.0 * zeta * math.sqrt(k * m)
    assert integrated_spring_damper_peak(m, k, c) == pytest.approx(
        spring_damper_peak_ratio(zeta), abs=2e-3)


def _robot_deviation(k: float, force: np.ndarray) -> np.ndarray:
    """Measured handle deviation (n, B) m along x2 of the simulated robot under the TNVIC with
    a constant target and stiffness ``k`` (N/m) on both axes, for B push waveforms ``force``
    (n, B) N along x2; no sensor noise."""
    n, batch = force.shape
    dt = 1e-3
    t = np.arange(n) * dt
    start = (0.1, 0.1)
    table = ControlTable(t, np.tile(start, (n, 1)), np.zeros(n), np.full(n, k), np.full(n, k),
                         TAU, dt, [])
    robot = simulated_robot(RobotParameters(), ConstantForce(np.zeros((n, batch)), force),
                            (np.full(batch, start[0]), np.full(batch, start[1])),
                            (np.zeros((n, batch)), np.zeros((n, batch))))
    limits = SafetyLimits(k_max=1800.0, max_speed=10.0, force_trip=10 * F)
    controller = make_controller(table, limits, None, ops=ArrayOps, batch=batch)
    return run_paths_batch(robot, controller, n, batch).x2 - start[1]


@pytest.mark.parametrize("k", [100.0, 300.0, 1800.0])
def test_a_step_push_deflects_the_handle_to_f_over_k_without_overshoot(k):
    n = 3000
    t = np.arange(n) * 1e-3
    step = np.where(t >= 0.5, F, 0.0)[:, None]
    deviation = _robot_deviation(k, step)[:, 0]
    static = F / k
    zeta = TAU * k / (2.0 * math.sqrt(k * RobotParameters().mass))
    assert deviation.max() <= static * (1 + 1e-3)
    assert deviation[-1] == pytest.approx(static, rel=2e-3)  # settled after 16 tau
    # a spring-damper with the robot's mass would overshoot at k = 100 N/m (zeta 0.61);
    # the handle does not
    if zeta < 1:
        assert deviation.max() < static * (1 + 0.5 * (spring_damper_peak_ratio(zeta) - 1))


def test_square_and_sine_pushes_never_deflect_beyond_f_over_k():
    n, k = 6000, 1800.0
    t = np.arange(n) * 1e-3
    waves = []
    for hz in (0.2, 0.5, 1.0, 2.0, 5.0):
        arg = 2 * math.pi * hz * t
        waves += [F * np.where(np.sin(arg) >= 0, 1.0, -1.0), F * np.sin(arg)]
    deviation = _robot_deviation(k, np.column_stack(waves))
    assert np.abs(deviation).max() <= F / k * (1 + 1e-3)
    # the slowest square wave reaches the full static deflection both ways
    assert np.abs(deviation[:, 0]).max() == pytest.approx(F / k, rel=5e-3)


def _schedule_through(mu: np.ndarray) -> Schedule:
    n = mu.shape[0]
    ones = np.ones(n)
    return Schedule(t=np.arange(n) * 1e-3, mu=mu, sigma=np.tile(np.eye(2) * 1e-6, (n, 1, 1)),
                    theta=np.zeros(n), sigma_t=ones * 1e-3, sigma_n=ones * 1e-3,
                    k_t=ones * 1800.0, k_n=ones * 1800.0, c_t=ones * TAU * 1800.0,
                    c_n=ones * TAU * 1800.0, f_max=F, k_max=1800.0, tau=TAU)


def test_margin_counts_the_learnt_paths_offset_from_the_openings_centre():
    task = load_task(TASK).task  # D: 25 mm wide; handle 5 mm, wall 1 mm
    gap = next(g for g in task.gaps if g.name == "D")
    a = math.radians(gap.wall_angle_deg)
    u, nu = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    across = np.linspace(-0.03, 0.03, 601)  # 0.1 mm steps across the wall line
    for off in (0.8e-3, -0.8e-3, 0.0):
        # a straight path at an angle to the wall, crossing it `off` along from the centre,
        # with the crossing between two samples (so the interpolation is what finds it)
        along = off + 0.4 * (across + 0.05e-3)
        mu = np.asarray(gap.centre) + along[:, None] * u + (across + 0.05e-3)[:, None] * nu
        schedule = _schedule_through(mu)
        assert crossing_offsets(schedule, task)["D"] == pytest.approx(abs(off), abs=1e-12)
        margins = capacity_margins(task, F, 1800.0, schedule)
        # by hand: 12.5 - (5 + 0.5) - 10/1800 - |off| mm
        assert margins["D"] == pytest.approx(12.5e-3 - 5.5e-3 - F / 1800.0 - abs(off),
                                             abs=1e-12)
    # with k_max 1500 N/m the centre line holds (7.00 - 6.67 = +0.33 mm) but a path 0.8 mm
    # off it does not: the problem names the offset and asks for centred demonstrations
    mu = np.asarray(gap.centre) + (0.8e-3 + 0.4 * across)[:, None] * u + across[:, None] * nu
    off_centre = dataclasses.replace(_schedule_through(mu), k_max=1500.0)
    assert capacity_problems(task, F, 1500.0) == []
    (only,) = capacity_problems(task, F, 1500.0, off_centre)
    assert "crosses 0.80 mm off the opening's centre" in only
    assert "0.47 mm more than its clear half-opening" in only
    assert "demonstrations through the middle of the opening" in only

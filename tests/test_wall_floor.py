"""The wall floor every run gets (rlfd_cli.control.tuning.WALL_FLOOR): k >= f_max / c(t),
c the mean path's clearance to the nearest wall, so that a full push, which the first-order
rendered impedance never takes beyond f_max / k (tests/test_capacity_dynamics.py), stays off
the walls. Checked against a hand computation on a path along a wall at a known distance."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import run_cli
from rlfd_cli.control.tuning import WALL_FLOOR, Tuning, apply_tuning, floor_of
from rlfd_cli.files.session import read_session
from rlfd_cli.files.task import load_task
from rlfd_cli.model.schedule import Schedule

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "sample_data" / "task_two_gaps.yaml"
F_MAX, K_MAX, TAU = 10.0, 1800.0, 0.15


def _along_the_wall(distance: float, k: float, n: int = 101) -> tuple[Schedule, object]:
    """A schedule whose mean path runs along gap D's solid wall piece (s = 20..40 mm past
    the opening's edge) at ``distance`` (m) from the wall's centre line, stiffness ``k`` on
    both axes; and the task."""
    task = load_task(TASK).task
    gap = next(g for g in task.gaps if g.name == "D")
    a = math.radians(gap.wall_angle_deg)
    u, v = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    s = gap.width / 2 + np.linspace(0.02, 0.04, n)
    mu = np.asarray(gap.centre) + s[:, None] * u - distance * v
    t = np.arange(n) * 1e-3
    ones = np.ones(n)
    schedule = Schedule(t, mu, np.tile(np.eye(2) * 1e-6, (n, 1, 1)), np.full(n, a), ones * 1e-3,
                        ones * 1e-3, k * ones, k * ones, TAU * k * ones, TAU * k * ones, F_MAX,
                        K_MAX, TAU)
    return schedule, task


def test_floor_of_is_the_wall_floor_or_a_higher_tuning():
    assert WALL_FLOOR == 1.0
    assert floor_of(None) == floor_of(Tuning()) == floor_of(Tuning(500.0)) == 1.0
    assert floor_of(Tuning(500.0, 1.5)) == 1.5
    assert floor_of(Tuning(None, 0.5)) == 1.0  # a tuning never lowers it


@pytest.mark.parametrize("distance_mm", [12.0, 20.0, 30.0])
def test_a_soft_schedule_near_a_wall_is_raised_to_f_max_over_the_clearance(distance_mm):
    distance = distance_mm * 1e-3
    schedule, task = _along_the_wall(distance, k=100.0)
    floored = apply_tuning(schedule, task, Tuning())
    # by hand: clearance = distance - reach (5 mm handle + half the 1 mm wall)
    clearance = distance - task.reach
    assert task.reach == pytest.approx(5.5e-3)
    expected = min(F_MAX / clearance, K_MAX)
    np.testing.assert_allclose(floored.k_n, expected, rtol=1e-9)
    np.testing.assert_allclose(floored.k_t, expected, rtol=1e-9)
    np.testing.assert_allclose(floored.c_n, TAU * expected, rtol=1e-9)
    # a full push then moves the handle f_max / k = the clearance at most: it just touches
    assert F_MAX / floored.k_n.min() <= clearance * (1 + 1e-9)
    # a tuning's higher floor raises it further, in proportion
    doubled = apply_tuning(schedule, task, Tuning(None, 2.0))
    np.testing.assert_allclose(doubled.k_n, min(2 * F_MAX / clearance, K_MAX), rtol=1e-9)


def test_a_stiff_schedule_or_a_far_wall_is_left_as_learnt():
    stiff, task = _along_the_wall(0.02, k=1500.0)  # 1500 > 10 / 0.0145 = 690 N/m
    np.testing.assert_array_equal(apply_tuning(stiff, task, Tuning()).k_n, stiff.k_n)
    far, task = _along_the_wall(0.12, k=100.0)  # 10 / 0.1145 = 87 N/m < 100
    np.testing.assert_array_equal(apply_tuning(far, task, Tuning()).k_n, far.k_n)


def test_a_path_within_reach_of_a_wall_is_held_at_k_max():
    schedule, task = _along_the_wall(0.004, k=100.0)  # 4 mm < the 5.5 mm reach
    np.testing.assert_array_equal(apply_tuning(schedule, task, Tuning()).k_n, K_MAX)


@pytest.mark.slow
def test_checks_and_runs_say_they_had_the_wall_floor(tmp_path: Path) -> None:
    profile = ROOT / "profiles" / "paper.yaml"
    assert run_cli("record", "s.h5", "--profile", profile, "--task", TASK, "--trials", "3",
                   "--seed", "2", "-q", cwd=tmp_path).returncode == 0
    assert run_cli("fit", "s.h5", "-q", cwd=tmp_path).returncode == 0
    check = run_cli("check", "s.h5", "--runs", "20", "--json", cwd=tmp_path)
    assert check.returncode in (0, 8), check.stderr
    doc = json.loads(check.stdout)
    assert doc["settings"]["wall_floor_factor"] == 1.0
    raised = run_cli("check", "s.h5", "--runs", "20", "--floor-factor", "1.5", "--json",
                     cwd=tmp_path)
    assert json.loads(raised.stdout)["settings"]["wall_floor_factor"] == 1.5
    below = run_cli("check", "s.h5", "--runs", "20", "--floor-factor", "0.5", cwd=tmp_path)
    assert below.returncode == 2 and "--floor-factor" in below.stderr  # below the wall floor
    assert run_cli("assist", "s.h5", "--trials", "1", "--unchecked", "-q",
                   cwd=tmp_path).returncode == 0
    with read_session(tmp_path / "s.h5") as reader:  # the latest passing check's floor,
        assert reader.run_attrs("run_001")["wall_floor_factor"] == 1.5  # which assist takes

"""One run on floats equals the same run side by side on arrays, bit for bit (tickmath).

rlfd picks the faster path for the number of runs (:func:`rlfd_cli.tickmath.on_arrays`), so
a run's stored numbers must not depend on how many runs went with it: every log below is
compared with ``np.array_equal``, not with a tolerance.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rlfd_cli.control.energy import TankSettings
from rlfd_cli.control.phase import PHASE_LAW
from rlfd_cli.control.safety import STOP_FORCE_TRIP, STOP_NONE, SafetyLimits
from rlfd_cli.control.tnvic import control_table
from rlfd_cli.files.task import load_task
from rlfd_cli.sim.montecarlo import simulate_chunk
from rlfd_cli.sim.practice import practise_alone, practise_assisted
from rlfd_cli.sim.pushes import draw_push
from rlfd_cli.sim.robot import RobotParameters
from rlfd_cli.sim.scenarios import run_rng, simulate_assisted
from rlfd_cli.tickmath import ARRAY_PATH_FROM_RUNS, ArrayOps, ScalarOps, on_arrays
from sim_helpers import DT, SAMPLE_TASK, make_schedule

LOG_KEYS = ("t", "position", "command", "force", "e")


@pytest.fixture(scope="module")
def task():
    return load_task(SAMPLE_TASK).task


def _tables(task):
    """A 0.4 s schedule from A toward gap C with varying stiffness, on each reference."""
    n = 400
    s = np.arange(n) / (n - 1)
    shape = 10 * s**3 - 15 * s**4 + 6 * s**5
    a, b = task.start_array, np.array([0.09, 0.11])
    mu = a + (b - a) * shape[:, None]
    sched = make_schedule(mu, math.atan2(b[1] - a[1], b[0] - a[0]),
                          600.0 + 300.0 * np.sin(2 * np.pi * s), 1800.0 - 600.0 * s)
    lim = SafetyLimits(k_max=1800.0, force_trip=25.0,
                       workspace=(tuple(task.workspace.x1), tuple(task.workspace.x2)))
    return {"clock": (control_table(sched, lim), lim),
            "progress": (control_table(sched, lim, PHASE_LAW), lim),
            "sigma": (sched.sigma_t, sched.sigma_n)}


@pytest.fixture(scope="module")
def tables(task):
    return _tables(task)


def assert_identical(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert (x.stop_reason, x.stop_time) == (y.stop_reason, y.stop_time)
        for key in LOG_KEYS:
            assert np.array_equal(getattr(x, key), getattr(y, key)), key
        assert x.extra.keys() == y.extra.keys()
        for key in x.extra:
            assert np.array_equal(x.extra[key], y.extra[key]), key


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, width=64),
       st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=40))
def test_the_float_tanh_is_numpys_on_arrays(x, others):
    values = np.array([x, *others])
    assert ScalarOps.tanh(x) == ArrayOps.tanh(values)[0]
    assert all(ScalarOps.tanh(v) == w for v, w in zip(others, ArrayOps.tanh(values)[1:],
                                                      strict=True))


def test_the_path_is_floats_for_few_runs_arrays_for_many_and_as_asked():
    assert not on_arrays(1) and not on_arrays(1, True)
    assert not on_arrays(ARRAY_PATH_FROM_RUNS - 1) and on_arrays(ARRAY_PATH_FROM_RUNS)
    assert on_arrays(2, True) and not on_arrays(500, False)


@pytest.mark.parametrize("reference", ["clock", "progress"])
def test_patient_runs_alone_equal_side_by_side(task, tables, reference):
    table, lim = tables[reference]
    arrays = simulate_assisted(table, lim, task, 10.0, 11, [0, 1, 2], side_by_side=True)
    floats = simulate_assisted(table, lim, task, 10.0, 11, [0, 1, 2], side_by_side=False)
    assert all(log.stop_reason == STOP_NONE for log in arrays)
    assert_identical(arrays, floats)
    assert_identical(floats, simulate_assisted(table, lim, task, 10.0, 11, [0, 1, 2]))


def test_pushes_with_a_trip_and_the_tank_alone_equal_side_by_side(task, tables):
    table, lim = tables["progress"]
    forces = [(7.0, 7.0), (-7.0, 7.0), (30.0, 0.0)]  # the last one trips at 25 N
    arrays = simulate_assisted(table, lim, task, 10.0, 0, [0, 1, 2], worst_case=forces,
                               side_by_side=True)
    assert [log.stop_reason for log in arrays] == [STOP_NONE, STOP_NONE, STOP_FORCE_TRIP]
    assert_identical(arrays, simulate_assisted(table, lim, task, 10.0, 0, [0, 1, 2],
                                               worst_case=forces, side_by_side=False))
    tank = TankSettings(enabled=True, t_max=0.05)
    assert_identical(
        simulate_assisted(table, lim, task, 10.0, 3, [0, 1], tank=tank, side_by_side=True),
        simulate_assisted(table, lim, task, 10.0, 3, [0, 1], tank=tank, side_by_side=False))


@pytest.mark.parametrize("reference", ["clock", "progress"])
def test_practising_runs_alone_equal_side_by_side(task, tables, reference):
    table, lim = tables[reference]
    n, batch = table.t.shape[0] + table.run_ticks_extra + 200, 3
    rng = np.random.default_rng(5)
    t = np.arange(n) * DT
    plan = table.mu[np.minimum(np.arange(n), table.t.shape[0] - 1)]
    pos = plan[:, None, :] + rng.normal(0.0, 0.002, (n, batch, 2))
    vel = rng.normal(0.0, 0.01, (n, batch, 2))
    shake = 0.3 * np.sin(2 * np.pi * 5.0 * t)[:, None, None] * np.ones((1, batch, 2))
    noise = (rng.normal(0.0, 0.05, (n, batch)), rng.normal(0.0, 0.05, (n, batch)))
    k_t = table.k_t[:, None] * np.array([0.5, 1.0, 2.0])  # each run its own stiffness
    k_n = table.k_n[:, None] * np.array([1.0, 0.7, 3.0])  # 3x: above k_max, capped
    arm = (np.array([300.0, 200.0, 400.0]), np.array([20.0, 15.0, 30.0]))
    args = (table, lim, k_t, k_n, pos, vel, shake, noise, *arm, 10.0, RobotParameters())
    assert_identical(practise_assisted(*args, side_by_side=True),
                     practise_assisted(*args, side_by_side=False))
    alone = (task.start, pos, vel, shake, noise, *arm, 10.0, RobotParameters())
    for x, y in zip(practise_alone(*alone, side_by_side=True),
                    practise_alone(*alone, side_by_side=False), strict=True):
        assert np.array_equal(x.position, y.position) and np.array_equal(x.force, y.force)


@pytest.mark.parametrize("reference", ["clock", "progress"])
def test_check_runs_alone_equal_side_by_side(task, tables, reference):
    """A check's chunk of pushes and patients (runs 0-4 of seed 2 and its first patient run)
    scores the same on floats as on arrays; the trip at 8 N stops the pushes at their own
    ticks, so each run's log is held after a different stop."""
    table, lim = tables[reference]
    lim = replace(lim, force_trip=8.0)
    tank = TankSettings(enabled=True, t_max=0.05) if reference == "progress" else None
    patient = next(k for k in range(5, 200) if draw_push(run_rng(2, k), k, 10.0,
                                                         task.movement_time).kind == "patient")
    indices = [0, 1, 2, 3, 4, patient]
    runs = [simulate_chunk(table, lim, task, 10.0, 2, indices, tables["sigma"], tank,
                           side_by_side=way) for way in (True, False)]
    assert len({p.kind for p in runs[0].pushes}) >= 3
    stops = [r for r in runs[0].reasons if r != STOP_NONE]
    assert 2 <= len(stops) < len(indices)
    for name in ("indices", "pushes", "reasons"):
        assert getattr(runs[0], name) == getattr(runs[1], name)
    for name in ("clearance", "passage", "final_distance", "dev_sigma", "dev_sigma_free",
                 "paths", "mean_k", "rms_dev", "rms_path_dev"):
        assert np.array_equal(getattr(runs[0], name), getattr(runs[1], name),
                              equal_nan=True), name
    assert runs[0].audit.keys() == runs[1].audit.keys()
    for key in runs[0].audit:
        assert np.array_equal(runs[0].audit[key], runs[1].audit[key], equal_nan=True), key

"""The wall floor counts the deviation's lag: with c = tau k the deviation under a push
follows F / k through a first-order lag, so where the room to the wall shrinks faster than
the lag, a floor k >= f_max / room at each tick lets the deviation built up under the softer
stiffness just before reach the wall (measured: 39 of 1000 check runs on a layout whose
wall's free end the path passes, below). Checked against an independent integration of the
rendered impedance, hand-derived cases, and the check itself."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import run_cli
from rlfd_cli.control.tuning import crossing_offsets, lag_floor

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "sample_data" / "task_two_gaps.yaml"
PROFILE = ROOT / "profiles" / "paper.yaml"
DT, F_MAX, K_MAX, TAU = 1e-3, 10.0, 1800.0, 0.15


def deviation_under_full_push(k: np.ndarray, lag: float, substeps: int = 20) -> np.ndarray:
    """|xi| at the end of each tick (n,) m under a constant f_max push, from rest at the
    first tick's deflection: the ODE lag xi' = f_max / k(t) - xi, k held over each tick,
    integrated by classical Runge-Kutta (independent of lag_floor's exact recurrence)."""
    h = DT / substeps
    xi = F_MAX / k[0]
    out = np.empty(k.shape[0])
    for i, ki in enumerate(k):
        target = F_MAX / ki

        def f(x: float, target: float = target) -> float:
            return (target - x) / lag

        for _ in range(substeps):
            k1 = f(xi)
            k2 = f(xi + h / 2 * k1)
            k3 = f(xi + h / 2 * k2)
            k4 = f(xi + h * k3)
            xi += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[i] = xi
    return out


def test_constant_room_gives_the_static_floor():
    """Where the room does not change, f_max / k <= room at each tick is exactly enough."""
    k = np.linspace(200.0, 1700.0, 400)
    room = np.full(400, 0.008)  # 10 N / 8 mm = 1250 N/m
    floored = lag_floor(k, room, F_MAX, K_MAX, TAU, DT)
    np.testing.assert_allclose(floored, np.maximum(k, 1250.0), rtol=1e-12)


def test_a_step_down_in_room_is_met_by_stiffening_ahead_of_it():
    """Room 20 mm, then 8 mm from 1 s on; learnt k 500 N/m throughout. The static floor
    (1250 N/m from 1 s) leaves the deviation at 20 mm when the room is 8 mm: by hand, the
    lag takes tau ln((20 - 5.56) / (8 - 5.56)) = 0.27 s to bring it under 8 mm even at
    k_max. The lag floor starts rising that long before and meets the room at every tick."""
    n = 2000
    room = np.where(np.arange(n) < 1000, 0.020, 0.008)
    k = np.full(n, 500.0)
    static = np.maximum(k, F_MAX / room)
    assert deviation_under_full_push(static, TAU)[1000] > 0.019  # into the wall
    floored = lag_floor(static, room, F_MAX, K_MAX, TAU, DT)
    assert np.all(deviation_under_full_push(floored, TAU) <= room * (1 + 1e-9))
    first = int(np.argmax(floored > static))  # where it starts to stiffen
    lead = (1000 - first) * DT
    by_hand = TAU * math.log((0.020 - F_MAX / K_MAX) / (0.008 - F_MAX / K_MAX))
    assert by_hand - DT <= lead <= by_hand + 0.01  # at k_max first, then as needed
    np.testing.assert_allclose(floored[1001:], static[1001:], rtol=1e-12)  # the room's


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), lag_rate=st.sampled_from([0.5, 1.0, 3.0]))
def test_the_deviation_never_exceeds_the_room_and_the_floor_is_least(seed, lag_rate):
    """Random learnt stiffness and a room that narrows and widens (always wide enough for
    k_max): the full push's deviation stays within the room at every tick, the floor only
    raises k, never past k_max, and no raised tick can be lowered by 1 % without the
    deviation leaving the room at some tick."""
    rng = np.random.default_rng(seed)
    n = 600
    smooth = np.convolve(rng.normal(size=n + 99), np.ones(100) / 100, mode="valid")
    room = F_MAX / K_MAX * 1.05 + 0.004 * (1 + np.tanh(3 * smooth))
    k = rng.uniform(100.0, 1700.0, n)
    lag = TAU * lag_rate
    floored = lag_floor(k, room, F_MAX, K_MAX, lag, DT)
    assert np.all(floored >= k) and np.all(floored <= K_MAX)
    assert np.all(deviation_under_full_push(floored, lag) <= room * (1 + 1e-7))
    raised = np.flatnonzero((floored > k * (1 + 1e-9)) & (floored < K_MAX))
    for i in rng.choice(raised, size=min(3, raised.size), replace=False):
        lowered = floored.copy()
        lowered[i] *= 0.99
        assert np.any(deviation_under_full_push(lowered, lag) > room * (1 + 1e-7))


def test_the_crossing_is_through_the_wall_not_its_line_beyond_the_wall(tmp_path):
    """A path that meets the wall's line beyond the wall's end first (a hairpin around it)
    and then passes through the opening 2 mm off centre is 2 mm off centre, not the first
    meeting's distance."""
    from types import SimpleNamespace

    from rlfd_cli.files.task import load_task

    task = load_task(TASK).task
    d = task.gaps[1]  # D: centre (0.30, 0.18), horizontal wall 0.3 m long
    x1 = np.concatenate([np.full(50, 0.50), np.linspace(0.50, 0.302, 50), np.full(50, 0.302)])
    x2 = np.concatenate([np.linspace(0.10, 0.25, 50), np.full(50, 0.25),
                         np.linspace(0.25, 0.10, 50)])
    schedule = SimpleNamespace(mu=np.column_stack([x1, x2]))
    offsets = crossing_offsets(schedule, SimpleNamespace(gaps=[d]))
    assert offsets["D"] == pytest.approx(0.002, abs=1e-3)


OBLIQUE = {  # the sample task with D's wall turned 30 deg and 10 cm long: the path passes
    # its free end, 13-14 mm away, where the demonstrations spread (k_n 230-700 N/m)
    "gaps": [{"name": "C", "centre": [0.13, 0.12], "width": 0.04, "wall_angle_deg": 90.0,
              "wall_length": 0.24},
             {"name": "D", "centre": [0.3, 0.18], "width": 0.025, "wall_angle_deg": 30.0,
              "wall_length": 0.1}],
    "task_id": "oblique-d",
}


@pytest.mark.slow
def test_a_wall_end_the_path_passes_is_safe_as_learnt(tmp_path):
    """With the static floor this session's check had 39 of 1000 runs touching D's wall at
    its free end (p0 -3.5 mm); with the lag floor none, on either reference."""
    data = yaml.safe_load(TASK.read_text())
    data.update(OBLIQUE)
    task = tmp_path / "oblique.yaml"
    task.write_text(yaml.safe_dump(data))
    session = tmp_path / "s.h5"
    assert run_cli("record", session, "--profile", PROFILE, "--task", task, "--trials", "5",
                   "--seed", "2", "-q").returncode == 0
    fit = run_cli("fit", session, "-q")
    assert fit.returncode == 0 and "no stiffness schedule can" not in fit.stderr
    for reference in ("progress", "clock"):
        check = run_cli("check", session, "--runs", "300", "--reference", reference, "-q")
        assert check.returncode == 0, check.stderr

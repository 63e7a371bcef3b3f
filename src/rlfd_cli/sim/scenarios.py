"""Seeded simulated sessions: demonstrations, the patient alone, and assisted runs.

Every run draws its randomness from ``numpy.random.default_rng([seed, index])``: the same
seed and run index give the same run, whether it is simulated alone or side by side.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.control.energy import TankSettings, make_controller
from rlfd_cli.control.safety import SafetyLimits
from rlfd_cli.control.tnvic import ControlTable
from rlfd_cli.robot.loop import (
    AssistLog,
    TrialLog,
    logged_state,
    record_transparent,
    run_assisted,
    run_assisted_batch,
)
from rlfd_cli.sim.people import (
    ConstantForce,
    DemonstrationStyle,
    ImpedanceHand,
    PatientStyle,
    demonstration_plan,
    patient_intention,
    tremor,
)
from rlfd_cli.sim.robot import RobotParameters, SimulatedRobot, sensor_noise, simulated_robot
from rlfd_cli.tickmath import ArrayOps, ScalarOps, on_arrays

#: After the schedule's end the final target is held this long (s) before the run ends.
HOLD_TIME = 1.0

#: Defaults of the simulated people and robot (frozen dataclasses, safe to share).
DEMONSTRATION = DemonstrationStyle()
PATIENT = PatientStyle()
ROBOT = RobotParameters()

#: The worst-case test's directions in the tangent-normal frame (Fig. 10), as unit signs.
WORST_CASE_SIGNS = ((1, 1), (1, -1), (-1, 1), (-1, -1))


def run_rng(seed: int, index: int) -> np.random.Generator:
    """The random generator of run ``index`` of a command run with ``seed``."""
    return np.random.default_rng([int(seed), int(index)])


def _seq(array: NDArray) -> Any:
    """Per-tick sequence for the tick code: a list for one run, the array itself for many."""
    return array.tolist() if array.ndim == 1 else array


def simulate_demonstration(task: Any, seed: int, index: int,
                           style: DemonstrationStyle = DEMONSTRATION,
                           params: RobotParameters = ROBOT) -> TrialLog:
    """One cooperative therapist-patient demonstration, the robot transparent."""
    robot, n = demonstration_robot(task, seed, index, style, params)
    return record_transparent(robot, n)


def demonstration_robot(task: Any, seed: int, index: int,
                        style: DemonstrationStyle = DEMONSTRATION,
                        params: RobotParameters = ROBOT) -> tuple[SimulatedRobot, int]:
    """The robot of demonstration ``index`` of ``seed`` with the therapist and patient
    holding it, and the demonstration's length in ticks (after it the hand holds still)."""
    rng = run_rng(seed, index)
    t, pos, vel = demonstration_plan(task, style, rng, params.dt)
    shake = tremor(rng, t, style.tremor_amplitude, PATIENT.tremor_hz)
    hand = ImpedanceHand.following(pos, vel, shake, style.guide_stiffness, style.guide_damping)
    noise = sensor_noise(rng, t.shape[0], params.sensor_noise)
    robot = simulated_robot(params, hand, (float(pos[0, 0]), float(pos[0, 1])), noise)
    return robot, int(t.shape[0])


def _patient_arrays(task: Any, f_max: float, style: PatientStyle, rng: np.random.Generator,
                    t: NDArray):
    pos, vel = patient_intention(task, style, rng, t)
    shake = tremor(rng, t, style.tremor_amplitude, style.tremor_hz)
    return pos, vel, shake


def simulate_unassisted(task: Any, f_max: float, seed: int, index: int,
                        style: PatientStyle = PATIENT,
                        params: RobotParameters = ROBOT) -> TrialLog:
    """The patient alone (Fig. 7a): the robot transparent, the patient aiming at B'."""
    rng = run_rng(seed, index)
    n = round((task.movement_time + HOLD_TIME) / params.dt) + 1
    t = np.arange(n) * params.dt
    pos, vel, shake = _patient_arrays(task, f_max, style, rng, t)
    hand = ImpedanceHand.following(pos, vel, shake, style.arm_stiffness, style.arm_damping,
                                   f_max)
    noise = sensor_noise(rng, n, params.sensor_noise)
    start = np.asarray(task.start, dtype=float)
    robot = simulated_robot(params, hand, (float(start[0]), float(start[1])), noise)
    return record_transparent(robot, n)


def start_position(task: Any, rng: np.random.Generator,
                   style: DemonstrationStyle = DEMONSTRATION) -> tuple[float, float]:
    """Where the patient's hand holds the handle when an assisted run begins (m): the task's
    start A with the start spread of the simulated demonstrations (never the model's mu(0);
    a real robot would use its measured position)."""
    offset = rng.normal(0.0, style.start_spread, 2)
    start = np.asarray(task.start, dtype=float) + offset
    return float(start[0]), float(start[1])


def worst_case_force(table: ControlTable, n_ticks: int, f_t: float, f_n: float):
    """A force constant in the tangent-normal frame (N), in world coordinates per tick."""
    theta = table.theta[np.minimum(np.arange(n_ticks), table.theta.shape[0] - 1)]
    c, s = np.cos(theta), np.sin(theta)
    return c * f_t - s * f_n, s * f_t + c * f_n


def run_ticks(table: ControlTable, params: RobotParameters = ROBOT) -> int:
    """Ticks of one assisted run: the schedule, the lag its reference may take to reach the
    schedule's end (0 on the clock, the lead/lag band on the progress reference), then the
    final target held for HOLD_TIME."""
    return table.t.shape[0] + table.run_ticks_extra + round(HOLD_TIME / params.dt)


def patient_robot(task: Any, f_max: float, seed: int, index: int, n_ticks: int,
                  style: PatientStyle = PATIENT, params: RobotParameters = ROBOT
                  ) -> SimulatedRobot:
    """The robot of assisted run ``index`` of ``seed`` with the simulated patient holding
    it, drawn exactly as :func:`simulate_assisted` draws that run for ``n_ticks`` ticks (the
    robot emulator's runs, compared with the in-process ones)."""
    rng = run_rng(seed, index)
    t = np.arange(n_ticks) * params.dt
    pos, vel, shake = _patient_arrays(task, f_max, style, rng, t)
    noise = sensor_noise(rng, n_ticks, params.sensor_noise)
    start = start_position(task, rng)
    return _robot(("hand", pos, vel, shake), noise, start, style, f_max, params, ScalarOps)


def simulate_assisted(table: ControlTable, limits: SafetyLimits, task: Any, f_max: float,
                      seed: int, indices: list[int], *,
                      worst_case: list[tuple[float, float]] | None = None,
                      style: PatientStyle = PATIENT,
                      params: RobotParameters = ROBOT,
                      side_by_side: bool | None = None,
                      tank: TankSettings | None = None) -> list[AssistLog]:
    """Assisted runs (one per index): the simulated patient, or with ``worst_case`` a
    constant (F_T, F_N) force per run instead of the patient (Fig. 10). With an enabled
    ``tank`` the controller is :class:`rlfd_cli.control.energy.TankTNVIC` and each log's
    ``extra`` holds the applied k_t, k_n, k_tn (N/m) and the tank level (J) per tick; on the
    progress reference ``extra["j"]`` the table index each tick read. ``side_by_side``:
    the runs on (B,) arrays (True), one by one on floats (False), or whichever is faster
    (None, :func:`rlfd_cli.tickmath.on_arrays`); the logs are the same bit for bit."""
    state = logged_state(table, tank)
    n = run_ticks(table, params)
    t = np.arange(n) * params.dt
    rngs = [run_rng(seed, i) for i in indices]
    people: list[tuple[Any, ...]] = []
    for k, rng in enumerate(rngs):
        if worst_case is None:
            pos, vel, shake = _patient_arrays(task, f_max, style, rng, t)
            people.append(("hand", pos, vel, shake))
        else:
            people.append(("force", *worst_case_force(table, n, *worst_case[k])))
    noises = [sensor_noise(rng, n, params.sensor_noise) for rng in rngs]
    starts = [start_position(task, rng) for rng in rngs]  # drawn last: other draws unchanged
    if not on_arrays(len(indices), side_by_side):  # the same results either way
        return [run_assisted(_robot(p, nz, st, style, f_max, params, ScalarOps),
                             make_controller(table, limits, tank), n, state)
                for p, nz, st in zip(people, noises, starts, strict=True)]
    batch = len(indices)
    stacked = tuple(np.stack([nz[a] for nz in noises], axis=1) for a in (0, 1))
    if worst_case is None:
        person = ("hand", *(np.stack([p[j] for p in people], axis=1) for j in (1, 2, 3)))
    else:
        person = ("force", *(np.stack([p[j] for p in people], axis=1) for j in (1, 2)))
    begin = (np.array([st[0] for st in starts]), np.array([st[1] for st in starts]))
    robot = _robot(person, stacked, begin, style, f_max, params, ArrayOps)
    return run_assisted_batch(robot, make_controller(table, limits, tank, ops=ArrayOps,
                                                     batch=batch), n, batch, state)


def _robot(person: tuple, noise: Any, start: Any, style: PatientStyle, f_max: float,
           params: RobotParameters, ops: Any) -> SimulatedRobot:
    """Build the robot with the person holding it (arrays are (n,) or (n, B, ...))."""
    if person[0] == "hand":
        _, pos, vel, shake = person
        hand: Any = ImpedanceHand.following(pos, vel, shake, style.arm_stiffness,
                                            style.arm_damping, f_max, ops)
    else:
        hand = ConstantForce(_seq(person[1]), _seq(person[2]))
    return simulated_robot(params, hand, start, noise)

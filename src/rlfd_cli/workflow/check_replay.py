"""``rlfd check --replay N``: run N of the latest check again, alone, on the one-run (float)
path of the control loop, with the check's seed and settings, stored as an assisted run
(mode ``check_replay``) next to what the check recorded for it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rlfd_cli.control.energy import make_controller
from rlfd_cli.control.tuning import floor_of
from rlfd_cli.errors import InputError
from rlfd_cli.files.session import read_session
from rlfd_cli.files.session_store import SessionWriter
from rlfd_cli.files.task import LoadedTask, task_from_text
from rlfd_cli.files.writer import add_run
from rlfd_cli.geometry import evaluate_path
from rlfd_cli.model.interface import of_stored
from rlfd_cli.model.schedule import schedule_digest
from rlfd_cli.robot.loop import logged_state, run_assisted
from rlfd_cli.sim.montecarlo import n_ticks, robot_alone, scenario_inputs
from rlfd_cli.sim.people import PatientStyle
from rlfd_cli.sim.robot import RobotParameters
from rlfd_cli.workflow.assisting import run_arrays
from rlfd_cli.workflow.checking import (
    Setup,
    latest_check,
    load_for_check,
    make_setup,
    options_of_check,
)
from rlfd_cli.workflow.layout_schedules import layout_for_runs, schedule_on
from rlfd_cli.workflow.outcomes import run_attrs


def replay(session: Path, run_index: int, argv: list[str], *,
           task_override: LoadedTask | None = None) -> dict[str, Any]:
    """Simulate run ``run_index`` of the latest check again, alone (the one-run path), with
    the check's seed and settings; store it as an assisted run (mode ``check_replay``) and
    return its outcome next to what the check recorded."""
    with SessionWriter(session, argv, must_exist=True) as writer:
        with read_session(session) as reader:
            model, task, task_source, _ = load_for_check(reader, session, task_override)
            found = latest_check(reader)
            if found is None:
                raise InputError("the session has no check to replay: run rlfd check first",
                                 path=session)
            name, attrs = found
            if task_override is None and attrs.get("task_yaml"):
                task = task_from_text(attrs["task_yaml"], f"{session}:/checks/{name}")
                task_source = str(attrs.get("task_source", task_source))
                task_override = LoadedTask(task, attrs["task_yaml"],
                                           f"{session}:/checks/{name}")
            on_layout = schedule_on(model, reader, task_override)
            schedule = on_layout.schedule
            recorded = reader.check_arrays(name, ["run_index", "clearance"])
        runs = int(attrs.get("runs", 0))
        if not 0 <= run_index < runs:
            raise InputError(f"--replay: run {run_index} is not in {name} (runs 0 to "
                             f"{runs - 1})", path=session)
        if attrs.get("fit_id") != model.attrs.get("fit_id"):
            raise InputError(f"--replay: {name} checked {attrs.get('fit_id')}, but the current "
                             f"model is {model.attrs.get('fit_id')}", path=session)
        options = options_of_check(attrs)  # its seed, tuning, tank, reference and limits
        if of_stored(model).layout_dependent and attrs.get("schedule_sha256") not in (
                None, schedule_digest(schedule)):
            raise InputError(f"--replay: {name} checked another schedule than the one "
                             f"{model.attrs.get('fit_id')} gives on its layout; replay "
                             "with the task it checked (--task)", path=session)
        setup = make_setup(schedule, task, options)
        push, log, outcome = replay_one(setup, options.seed, run_index)
        arrays = run_arrays(log, setup.table)
        row = int(np.searchsorted(recorded["run_index"], run_index))
        checked = {g: float(recorded["clearance"][row, j]) for j, g in enumerate(task.gap_names)}
        attrs_of_run = run_attrs(
            log, setup.table, setup.limits, task, mode="check_replay", seed=options.seed,
            run_index=run_index, fit_id=model.attrs.get("fit_id"), task_source=task_source,
            wall_floor_factor=floor_of(setup.tuning), check=name, push=push.as_dict(),
            tuning=setup.tuning.as_attrs(), tank=setup.tank.as_attrs())
        with writer.change("assist", f"replay of run {run_index} of {name}: "
                           f"{push.describe()}") as h5:
            layout = layout_for_runs(h5, on_layout, task_override,
                                     str(model.attrs.get("fit_id")), session)
            if layout is not None:  # replayed on another layout: the run names it
                attrs_of_run["layout"] = layout
            run_name = add_run(h5, arrays, attrs_of_run)
    return {"run": run_name, "check": name, "run_index": run_index, "push": push.as_dict(),
            "description": push.describe(), "collisions": outcome.collisions,
            "goal_reached": outcome.goal_reached, "min_clearance_m": outcome.min_clearance,
            "check_min_clearance_m": checked}


def replay_one(setup: Setup, seed: int, index: int):
    """Run ``index`` of a check alone on the one-run (float) path: (push, log, outcome)."""
    s = setup.schedule
    style, params = PatientStyle(), RobotParameters()
    push, person, noise, start = scenario_inputs(setup.table, setup.task, s.f_max, seed,
                                                 index, style, params)
    n = n_ticks(setup.table, params)
    robot = robot_alone(push, person, noise, start, n, style, s.f_max, params)
    controller = make_controller(setup.table, setup.limits, setup.tank)
    log = run_assisted(robot, controller, n_ticks(setup.table, params),
                       logged_state(setup.table, setup.tank))
    return push, log, evaluate_path(log.position, setup.task)

"""``rlfd assist``: the simulated patient assisted by the TNVIC, every run stored."""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from rlfd_cli import bounds
from rlfd_cli.console import note, warn
from rlfd_cli.control.energy import TankSettings, energy_audit
from rlfd_cli.control.phase import (
    DEFAULT_REFERENCE,
    phase_law,
    read_indices,
)
from rlfd_cli.control.safety import FORCE_TRIP_FACTOR, MAX_SPEED_DEFAULT, SafetyLimits, spans
from rlfd_cli.control.tnvic import ControlTable, control_table
from rlfd_cli.control.tuning import apply_tuning, floor_of
from rlfd_cli.errors import InputError, RunStoppedError, StorageError
from rlfd_cli.files.profile import Profile
from rlfd_cli.files.session import read_session
from rlfd_cli.files.session_store import SessionWriter
from rlfd_cli.files.task import LoadedTask, task_from_text
from rlfd_cli.files.writer import add_run
from rlfd_cli.model.schedule import rotation, schedule_digest
from rlfd_cli.robot.loop import AssistLog
from rlfd_cli.robot.runs import assisted_over_link
from rlfd_cli.sim.people import PatientStyle
from rlfd_cli.sim.robot import RobotParameters
from rlfd_cli.sim.scenarios import WORST_CASE_SIGNS, run_ticks, simulate_assisted
from rlfd_cli.task.model import Task
from rlfd_cli.tickmath import on_arrays
from rlfd_cli.workflow import gate
from rlfd_cli.workflow.layout_schedules import PLAIN_MODEL_NOTE, layout_for_runs, schedule_on
from rlfd_cli.workflow.memory import budget_bytes, describe
from rlfd_cli.workflow.outcomes import person_run_attrs, run_attrs


@dataclass(frozen=True)
class AssistOptions:
    """What ``rlfd assist`` runs and with which safety limits (SI units)."""

    trials: int = 3
    seed: int = 0
    worst_case: bool = False
    # None: the passing check's value (rlfd_cli.workflow.gate), else the default
    # (MAX_SPEED_DEFAULT m/s; FORCE_TRIP_FACTOR * f_max N; no rise limit; no tank).
    max_speed: float | None = None
    stiffness_rise_limit: float | None = None
    force_trip: float | None = None
    side_by_side: bool | None = None  # None: whichever is faster (tickmath.on_arrays)
    tank: TankSettings | None = None  # the energy tank (off: the paper's controller)
    # Run although the safety gate refuses (recorded in the audit and with every run).
    unchecked: bool = False
    reference: str = DEFAULT_REFERENCE  # "clock" or "progress" (rlfd_cli.control.phase)
    patient_pace: float = 1.0  # the simulated patient intends F x the demonstrated pace
    # udp://HOST:PORT: drive that robot over the link (docs/robot-link.md), one run at a time.
    robot: str | None = None

    def __post_init__(self) -> None:
        """The option bounds of ``rlfd assist`` (rlfd_cli.options), for callers of the
        library too: an unbounded limit is an input error, never a crash."""
        bounds.check("assist", {
            "--seed": self.seed, "--trials": self.trials, "--max-speed": self.max_speed,
            "--stiffness-rise-limit": self.stiffness_rise_limit,
            "--force-trip": self.force_trip, "--patient-pace": self.patient_pace})
        if self.tank is not None:
            bounds.check("assist", {"--tank-max": self.tank.t_max})
        object.__setattr__(self, "reference", bounds.choose("assist", "--reference",
                                                            self.reference))


@dataclass(frozen=True)
class RunSummary:
    name: str
    mode: str
    label: str
    success: bool
    collisions: int
    goal_reached: bool
    final_distance: float
    stop_reason: str
    n_events: int
    min_clearance: dict[str, float] | None = None


def safety_limits(options: AssistOptions, k_max: float, f_max: float, task: Task) -> SafetyLimits:
    trip = options.force_trip if options.force_trip is not None else FORCE_TRIP_FACTOR * f_max
    speed = options.max_speed if options.max_speed is not None else MAX_SPEED_DEFAULT
    return SafetyLimits(k_max=k_max, max_speed=speed,
                        stiffness_rise_limit=options.stiffness_rise_limit, force_trip=trip,
                        workspace=task.workspace_bounds)


def read_index(log: AssistLog, table: ControlTable) -> np.ndarray:
    """The table index each tick of a run read (n,): the clock's, or the phase's when the
    run logged it (the progress reference)."""
    if "j" in log.extra:
        return log.extra["j"].astype(np.intp)
    return read_indices(log.t.shape[0], table.t.shape[0], table.dt)


def run_arrays(log: AssistLog, table: ControlTable) -> dict[str, np.ndarray]:
    """The datasets of /assistance/<run> from a closed-loop log (files.spec.RUN): target,
    deviation frame and stiffness at the index each tick read; with the energy tank the
    applied k_t, k_n and the tank level (tank_energy, J) per tick; on the progress
    reference the phase (s) per tick."""
    n = log.t.shape[0]
    idx = read_index(log, table)
    deviation = np.einsum("nij,nj->ni", rotation(table.theta[idx]), log.e) if n else log.e
    arrays = {"t": log.t, "position": log.position, "command": log.command,
              "target": table.mu[idx], "force": log.force, "deviation": deviation,
              "k_t": log.extra.get("k_t", table.k_t[idx]),
              "k_n": log.extra.get("k_n", table.k_n[idx])}
    if "tank" in log.extra:
        arrays["tank_energy"] = log.extra["tank"]
    if "j" in log.extra:
        arrays["phase"] = idx * table.dt
    return arrays


def run_energy(log: AssistLog, table: ControlTable) -> dict[str, float]:
    """The run's energy audit (J, :func:`rlfd_cli.control.energy.energy_audit`)."""
    n = log.t.shape[0]
    if n == 0:
        return {}
    idx = read_index(log, table)
    audit = energy_audit(log.e, table.theta[idx], log.extra.get("k_t", table.k_t[idx]),
                         log.extra.get("k_n", table.k_n[idx]), table.tau, table.dt,
                         k_tn=log.extra.get("k_tn"))
    return audit.as_attrs()


def run_events(log: AssistLog, table: ControlTable, limits: SafetyLimits) -> list[dict]:
    """Safety events of one run: the schedule's (cap, rise limit), speed limiting, the stop."""
    events = [dict(e) for e in table.events]
    if log.t.shape[0] > 1:
        step = np.linalg.norm(np.diff(log.command, axis=0), axis=1)
        limited = step >= limits.max_speed * table.dt * (1 - 1e-9)
        if limited.any():
            events.append({"kind": "speed_limited", "ticks": int(limited.sum()),
                           "limit_m_per_s": limits.max_speed,
                           "spans_s": spans(limited, log.t[1:])})
    if log.stop_reason != "none":
        force = log.stop_force or (math.nan, math.nan)
        events.append({"kind": "protective_stop", "reason": log.stop_reason,
                       "t_s": log.stop_time,
                       "force_n": [f if math.isfinite(f) else None for f in force]})
    return events


def _load_task(session: Path, reader_text: str | None,
               override: LoadedTask | None) -> tuple[Task, str]:
    if override is not None:
        return override.task, override.source
    if reader_text is None:
        raise InputError("the session has no task (its trials were imported from CSV): give "
                         "--task TASK.yaml", path=session)
    return task_from_text(reader_text, f"{session}:/task/yaml"), "session:/task"


#: Bytes per tick and run: simulation working set (inputs, noise, logs, stored arrays)...
WORKING_BYTES_PER_TICK = 480
#: ...and what a stored run may keep in memory until the commit: an upper bound (its 13
#: float64 columns gzipped; measured: about 70 kB per stored 12 s run, 6 B per tick, since
#: the runs are written to the working copy as each chunk ends).
STORED_BYTES_PER_TICK = 96
#: Memory one chunk of side-by-side runs may use.
CHUNK_BYTES = 128 * 2**20
BASELINE_BYTES = 200 * 2**20  # Python, numpy, h5py, the model


def runs_per_chunk(n_ticks: int, n_runs: int, side_by_side: bool | None) -> int:
    """How many runs to simulate side by side at once: all of them when they fit, else
    chunks of balanced size (24 runs in chunks of at most 23 go as 12 + 12, not 23 + 1)."""
    if side_by_side is False or n_runs <= 1:
        return 1
    cap = max(1, min(n_runs, CHUNK_BYTES // max(1, n_ticks * WORKING_BYTES_PER_TICK)))
    chunks = -(-n_runs // cap)
    return -(-n_runs // chunks)


def check_memory(session: Path, n_ticks: int, n_runs: int, chunk: int) -> None:
    """Refuse (exit 2) before starting when the runs would not fit in memory. The session's
    size does not count: a commit works on a kernel copy of it, written in place
    (files.session_store; peak 94 MB with a 795 MB session, benchmarks/bench_commit.py)."""
    need = (BASELINE_BYTES + n_runs * n_ticks * STORED_BYTES_PER_TICK
            + chunk * n_ticks * WORKING_BYTES_PER_TICK)
    budget = budget_bytes()
    if need > budget:
        room = budget - BASELINE_BYTES - n_ticks * WORKING_BYTES_PER_TICK
        most = max(0, int(room // (n_ticks * STORED_BYTES_PER_TICK)))
        hint = f"use --trials {most} or fewer" if most else "the runs are too long for " \
            "this machine"
        raise InputError(
            f"{n_runs} run(s) of {n_ticks / 1000:.0f} s at 1 kHz would need about "
            f"{describe(need)} of memory, more than the {describe(max(budget, 0))} available: "
            f"{hint} (nothing was run or written)", path=session)


#: Bytes a stored run takes on disk per tick (measured: 802 kB for a 12 s run, 67 B/tick;
#: with margin for runs that compress less).
DISK_BYTES_PER_TICK = 96


def check_disk(session: Path, n_ticks: int, n_runs: int) -> None:
    """Refuse (exit 5) before starting when the folder has no room for the commit: the
    working copy of the session plus the runs it adds (docs/session-format.md)."""
    try:
        size = session.stat().st_size
        free = shutil.disk_usage(session.parent).free
    except OSError:
        return  # unknown: a full disk is still a clean error at the commit
    need = size + n_runs * n_ticks * DISK_BYTES_PER_TICK
    if need > free:
        raise StorageError(
            f"not enough disk space: {n_runs} run(s) need about {describe(need)} in this "
            f"folder (a working copy of the session and the new runs), {describe(free)} "
            "free; nothing was run or written", path=session)


def _run_attrs(log: AssistLog, table: ControlTable, limits: SafetyLimits, task: Task,
               task_source: str, fit_id: Any, options: AssistOptions, profile: Profile,
               mode: str, index: int, force: tuple[float, float] | None,
               style: PatientStyle, params: RobotParameters,
               side_by_side: bool, wall_floor: float) -> tuple[dict[str, Any], str, int]:
    """The attributes of one stored run, its label and its number of safety events;
    ``wall_floor`` the factor of the wall floor the table was built with."""
    events = run_events(log, table, limits)
    person = style.as_attrs() if force is None else {"constant_force_tn": force}
    pace_or_push = ({"patient_pace": style.pace} if force is None
                    else {"worst_case_force_tn": list(force)})
    attrs = run_attrs(
        log, table, limits, task, mode=mode, seed=options.seed, run_index=index,
        fit_id=fit_id, task_source=task_source, wall_floor_factor=wall_floor,
        **person_run_attrs(log, profile.f_max, profile.k_max, profile.tau, events, params,
                           person, side_by_side),
        energy=run_energy(log, table), tank=(options.tank or TankSettings()).as_attrs(),
        **pace_or_push)
    label = (f"F_T={force[0]:+.2f} N, F_N={force[1]:+.2f} N" if force is not None
             else f"patient at {options.robot} run {index}" if options.robot is not None
             else f"patient seed {options.seed} run {index}")  # a robot's run draws nothing
    return attrs, label, len(events)


def _commit_details(labels: list[str], first: int, decision: gate.Decision,
                    ) -> dict[str, Any]:
    """The audit details of one commit: its runs' labels (from ``first`` on) and the gate's
    decision."""
    return {"runs": labels[first:], **decision.attrs()}


def assist_session(session: Path, options: AssistOptions, argv: list[str], *,
                   task_override: LoadedTask | None = None,
                   progress: Callable[[Iterable[Any], int], Iterable[Any]] = lambda x, n: x,
                   ) -> list[RunSummary]:
    """Simulate assisted runs with the session's current model and append each to it."""
    with SessionWriter(session, argv, must_exist=True) as writer:
        writer.verify_once()  # a damaged file is refused before anything else is said
        with read_session(session) as reader:
            model = reader.fitted_model()
            task, task_source = _load_task(session, reader.task_text(), task_override)
            # A task-parameterised model reproduces its schedule for another layout; a plain
            # model's runs there use its own (workflow.layouts).
            on_layout = schedule_on(model, reader, task_override)
            # The limits come from one place: the patient's /profile; the model's copy must
            # agree with it, and the reader checked the schedule against that copy and the
            # 1 ms period.
            profile = gate.session_limits(reader, model)  # /profile, the model's copy agreeing
            decision = gate.decide(
                reader, schedule_digest(on_layout.schedule), model.attrs.get("fit_id"), task,
                k_max=profile.k_max, f_max=profile.f_max, command="assist", session=session,
                request=gate.Request(
                    max_speed=options.max_speed, force_trip=options.force_trip,
                    stiffness_rise_limit=options.stiffness_rise_limit, tank=options.tank,
                    reference=options.reference,
                    worst_case=options.worst_case, unchecked=options.unchecked))
        if on_layout.new_layout and not on_layout.reproduced and task_override is not None:
            note(PLAIN_MODEL_NOTE.format(fit_id=model.attrs.get("fit_id"),
                                         source=task_override.source))
        settings = decision.settings
        # The check's tuned settings are what runs (the gate took each one not given).
        schedule = apply_tuning(on_layout.schedule, task, settings.tuning,
                                phase_law(options.reference))
        floor_factor = settings.floor_factor  # stored with each run when applied
        options = replace(options, max_speed=settings.max_speed,
                          force_trip=settings.force_trip,
                          stiffness_rise_limit=settings.stiffness_rise_limit,
                          tank=settings.tank if settings.tank.enabled else None)
        if decision.check and not settings.tuning.is_default:
            note(f"using the settings of the passing check {decision.check}: "
                 f"{settings.tuning.describe()}")
        if decision.check and decision.allowed[1]:
            probability, collided = decision.allowed
            warn(f"{decision.check} passed with {collided} of its runs touching a wall, as "
                 f"its --max-collision-probability {probability:g} allowed")
        if decision.check and settings.tank.enabled:
            note(f"using the energy tank of the passing check ({settings.tank.t_max:g} J)")
        limits = safety_limits(options, profile.k_max, profile.f_max, task)
        table = control_table(schedule, limits, phase_law(options.reference))
        if options.worst_case:
            amplitude = schedule.f_max / math.sqrt(2.0)
            forces = [(a * amplitude, b * amplitude) for a, b in WORST_CASE_SIGNS]
            indices = list(range(len(forces)))
        else:
            forces = None
            # Run k of this command draws from default_rng([seed, k]) whatever the session
            # held before: the same command gives the same runs on any session.
            indices = list(range(options.trials))
        style = PatientStyle(pace=options.patient_pace)
        params = RobotParameters()
        mode = "worst_case" if forces else "patient"
        if options.robot is not None:
            if forces:
                raise InputError("--worst-case pushes with the simulator's constant force; "
                                 "it cannot be run with --robot")
            if options.patient_pace != 1.0:
                raise InputError("--patient-pace sets the in-process simulated patient; with "
                                 "--robot the person at the robot sets the pace")
            options = replace(options, side_by_side=False)
        refused = ""
        n_ticks = run_ticks(table, params)
        chunk = runs_per_chunk(n_ticks, len(indices), options.side_by_side)
        check_memory(session, n_ticks, len(indices), chunk)
        check_disk(session, n_ticks, len(indices))
        if decision.check is None:  # said once nothing else can refuse the command
            warn(f"running unchecked (--unchecked): {decision.reason}; recorded in the audit "
                 "and with every run")
        summaries: list[RunSummary] = []
        labels: list[str] = []

        committed = 0  # runs in the commits before the current one

        def summary() -> str:
            these = summaries[committed:]
            successes = sum(r.success for r in these)
            drawn = f"at {options.robot}" if options.robot is not None else \
                f"seed {options.seed}"
            return f"{len(these)} {mode} run(s), {successes} successful ({drawn})"

        # Simulated: one atomic change for the whole command; runs are simulated in chunks
        # and stored (compressed) as each chunk ends, so memory stays bounded by a chunk.
        # Over the robot link one change per run, committed as it ends: a run measured on
        # a person is never lost to a later Ctrl-C or failure (as record --robot keeps each
        # trial).
        starts = list(range(0, len(indices), chunk))
        over_link = options.robot is not None  # the bar counts runs, or the chunks of one commit
        commits = [[b] for b in starts] if over_link else [starts]
        for group in (progress(commits, len(commits)) if over_link else commits):
            committed = len(summaries)
            with writer.change("assist", summary, details=partial(
                    _commit_details, labels, committed, decision)) as h5:
                layout = layout_for_runs(h5, on_layout, task_override, str(
                    model.attrs.get("fit_id")), session)
                for begin in (group if over_link else progress(group, len(group))):
                    part = indices[begin:begin + chunk]
                    part_forces = forces[begin:begin + chunk] if forces else None
                    links: list[dict[str, Any]] = []
                    if options.robot is not None:
                        linked = assisted_over_link(options.robot, table, limits,
                                                    options.tank, part, n_ticks)
                        logs, links, refused = linked.logs, linked.links, linked.refused
                        if refused and not logs and not summaries:  # nothing done
                            raise RunStoppedError(f"{refused}; nothing was run or written",
                                                  path=session)
                    else:
                        logs = simulate_assisted(table, limits, task, profile.f_max,
                                                 options.seed, part, worst_case=part_forces,
                                                 style=style, params=params,
                                                 side_by_side=options.side_by_side,
                                                 tank=options.tank)
                    for k, log in enumerate(logs):
                        force = part_forces[k] if part_forces else None
                        attrs, label, n_events = _run_attrs(
                            log, table, limits, task, task_source, model.attrs.get("fit_id"),
                            options, profile, mode, part[k], force, style, params,
                            on_arrays(len(logs), options.side_by_side),
                            floor_of(settings.tuning))
                        if floor_factor:
                            attrs["stiffness_floor_factor"] = floor_factor
                        attrs.update(decision.attrs())
                        if layout is not None:
                            attrs["layout"] = layout
                        if links:  # over the link: its address and the link's timing
                            attrs.update(backend=options.robot,
                                         robot={"backend": options.robot},
                                         person={"held_by": "whoever is at the robot"},
                                         link=links[k])
                        name = add_run(h5, run_arrays(log, table), attrs)
                        labels.append(label)
                        summaries.append(RunSummary(
                            name, mode, label, bool(attrs["success"]),
                            int(attrs["collisions"]), bool(attrs["goal_reached"]),
                            float(attrs["final_distance_m"]), log.stop_reason, n_events,
                            attrs.get("min_clearance_m")))
                    del logs
            if options.robot is not None and (refused or any(
                    s.stop_reason != "none" for s in summaries)):
                break  # over a link, no run starts after a stop: look at the robot first
    if refused:
        raise RunStoppedError(f"{refused}; {len(summaries)} run(s) done and stored",
                              path=session)
    return summaries

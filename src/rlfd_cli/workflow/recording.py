"""``rlfd record --task``: simulated demonstrations (or the patient alone) into a session.

Each trial is committed on its own as soon as it is simulated, so an interruption keeps every
trial finished before it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rlfd_cli.console import warn
from rlfd_cli.errors import InputError, RunStoppedError, StorageError
from rlfd_cli.files.profile import LoadedProfile
from rlfd_cli.files.session import read_session
from rlfd_cli.files.session_store import SessionWriter
from rlfd_cli.files.spec import DEMONSTRATIONS, UNASSISTED
from rlfd_cli.files.task import LoadedTask, task_from_text
from rlfd_cli.files.writer import (
    add_trial,
    ensure_profile,
    ensure_task,
    mark_multi_layout,
)
from rlfd_cli.geometry import evaluate_path
from rlfd_cli.sim.people import DemonstrationStyle, PatientStyle
from rlfd_cli.sim.robot import RobotParameters
from rlfd_cli.sim.scenarios import simulate_demonstration, simulate_unassisted
from rlfd_cli.workflow.outcomes import outcome_attrs
from rlfd_cli.workflow.sessions import (
    check_profile_matches,
    patient_for_new_session,
)


@dataclass(frozen=True)
class RecordedTrial:
    name: str
    kind: str
    run_index: int
    duration: float
    n_samples: int
    success: bool
    collisions: int
    final_distance: float
    left_workspace: bool


def check_task_matches(session: Path, loaded: LoadedTask) -> None:
    """Imported (CSV) trials are checked against, and stored with, the session's one task:
    refuse a different one (simulated trials may be on another layout: check_layout)."""
    if not session.exists():
        return
    with read_session(session) as reader:
        stored = reader.task_text()
    if stored is not None and task_from_text(stored, f"{session}:/task/yaml") != loaded.task:
        raise InputError("task differs from the one this session was recorded with; CSV "
                         "imports are checked against the session's task: give that one, "
                         "or record a new session", path=loaded.source)


def check_layout(session: Path, loaded: LoadedTask) -> bool:
    """Whether trials on ``loaded`` may join ``session``, and whether it is a layout other
    than the session's /task (True: the session becomes a multi-layout one). Refused (exit
    2): a different game (other gap names, or the same in another order), a task_id the
    session already holds with another layout, another layout in a version-1 session."""
    if not session.exists():
        return False
    with read_session(session) as reader:
        base = reader.task()
        layouts = reader.layouts()
        version = reader.attrs.get("format_version")
    if base is None or base == loaded.task:
        return False
    task = loaded.task
    if task.gap_names != base.gap_names:
        raise InputError(
            f"task {task.task_id!r} has gaps {', '.join(task.gap_names)} but this session's "
            f"game ({base.task_id!r}) has gaps {', '.join(base.gap_names)}, in that order: "
            f"it is another game, not a layout of this one; record it in a new session",
            path=loaded.source)
    for layout in [*layouts, None]:
        known = base if layout is None else layout.task
        if known.task_id == task.task_id and known != task:
            raise InputError(
                f"task_id {task.task_id!r} is already in this session with another layout "
                "(gaps or ends differ); give this layout its own task_id", path=loaded.source)
    if version == 1:
        raise InputError(f"{session} is a version-1 session, which holds one layout; record "
                         "other layouts in a new session", path=loaded.source)
    return True


def record_simulated(session: Path, profile: LoadedProfile | None, task: LoadedTask, *,
                     trials: int, seed: int, unassisted: bool, argv: list[str],
                     progress: Callable[[Iterable[int], int], Iterable[int]] = lambda x, n: x,
                     robot: str | None = None, duration: float | None = None,
                     ) -> list[RecordedTrial]:
    """Simulate ``trials`` trials with ``seed`` and commit each one to ``session``.

    Trial k of this command draws from ``default_rng([seed, k])`` whatever the session held
    before, so the same command gives the same trials on any session; appending with the
    seed of earlier trials repeats them (a note says so: give another --seed for new ones).
    With ``robot`` (udp://HOST:PORT) each trial is recorded from that robot over the link for
    ``duration`` s (default: the task's movement time plus 1 s), the robot transparent; a
    trial the watchdog stopped is kept and the command ends there (RunStoppedError, exit 7).
    """
    kind = UNASSISTED if unassisted else DEMONSTRATIONS
    params = RobotParameters()
    with SessionWriter(session, argv) as writer:
        check_profile_matches(writer, profile)
        other_layout = check_layout(session, task)
        patient = patient_for_new_session(writer, profile)
        f_max = profile.profile.f_max if profile else _stored_f_max(session)
        repeats = _same_seed(session, kind, seed, trials)
        if repeats:
            warn(f"{kind} {', '.join(repeats)} were drawn with --seed {seed} already: these "
                 "trials repeat them (give another --seed for new trials)")
        recorded: list[RecordedTrial] = []
        stopped = ""
        for index in progress(range(trials), trials):
            link: dict | None = None
            if robot is not None:
                log, link, stopped = _linked_trial(robot, task, index, f_max, duration)
                style = PatientStyle() if unassisted else DemonstrationStyle()
                source = f"robot:{robot}"
                if log is None:
                    break
            elif unassisted:
                style = PatientStyle()
                log = simulate_unassisted(task.task, f_max, seed, index, style, params)
                source = "simulator:patient-alone"
            else:
                style = DemonstrationStyle()
                log = simulate_demonstration(task.task, seed, index, style, params)
                source = "simulator:therapist-patient"
            outcome = evaluate_path(log.position, task.task)
            attrs = {"source": source, "kind": kind.rstrip("s"), "seed": seed,
                     "run_index": index, "task_id": task.task.task_id,
                     "task_source": task.source,
                     "person": style.as_attrs(), "robot": params.as_attrs(),
                     **outcome_attrs(outcome)}
            if link is not None:  # from the robot: whoever held it, the link's timing
                attrs.update(person={"held_by": "whoever is at the robot"},
                             robot={"backend": robot}, backend=robot, link=link,
                             stop_reason=log.stop_reason)
            on = f" on layout {task.task.task_id}" if other_layout else ""
            what = (f"trial from {robot} (run {index})" if link is not None else
                    f"simulated {source.split(':')[1]} trial (seed {seed}, run {index})")
            try:
                with writer.change("record", f"{what}{on}", patient_id=patient) as h5:
                    ensure_profile(h5, profile, str(session))
                    ensure_task(h5, task, str(session))
                    if other_layout:
                        mark_multi_layout(h5)
                    name = add_trial(h5, kind, log.t, log.position, log.force, attrs,
                                     task_text=task.text)
            except StorageError as exc:
                if not recorded:
                    raise
                kept = ", ".join(r.name for r in recorded)  # say which trials are safe
                raise StorageError(f"{exc.message}; the trials kept: {kept} ({len(recorded)} "
                                   f"of {trials})", path=exc.path) from None
            patient = None
            recorded.append(RecordedTrial(name, kind, index, float(log.t[-1]),
                                          int(log.t.shape[0]), outcome.success,
                                          outcome.collisions, outcome.final_distance,
                                          outcome.left_workspace))
            if stopped:
                break
    if stopped:
        raise RunStoppedError(f"{stopped}; {len(recorded)} trial(s) recorded and stored",
                              path=session)
    return recorded


def _linked_trial(robot: str, task: LoadedTask, index: int, f_max: float,
                  duration: float | None) -> tuple[Any, dict | None, str]:
    """One trial from the robot: (log or None when nothing could be kept, link_json, why it
    stopped or "")."""
    from rlfd_cli.control.safety import FORCE_TRIP_FACTOR
    from rlfd_cli.robot.runs import recorded_over_link
    from rlfd_cli.sim.scenarios import HOLD_TIME

    seconds = duration if duration is not None else task.task.movement_time + HOLD_TIME
    n = max(2, round(seconds / RobotParameters().dt))
    workspace = (tuple(task.task.workspace.x1), tuple(task.task.workspace.x2))
    linked = recorded_over_link(robot, [index], n, workspace, FORCE_TRIP_FACTOR * f_max)
    if linked.refused:
        return None, None, linked.refused
    log = linked.logs[0]
    why = "" if log.stop_reason == "none" else (
        f"protective stop in trial {index}: {log.stop_detail or log.stop_reason}")
    if log.t.shape[0] < 2:
        return None, None, why + " (nothing to keep: it stopped at once)"
    return log, linked.links[0], why


def _same_seed(session: Path, kind: str, seed: int, trials: int) -> list[str]:
    """The stored ``kind`` trials that trials 0..trials-1 of ``seed`` repeat (same seed and
    index), by name."""
    if not session.exists():
        return []
    with read_session(session) as reader:
        drawn = reader.trial_draws(kind)
    return [n for n, (s, index) in drawn.items() if s == seed and 0 <= int(index) < trials]


def _stored_f_max(session: Path) -> float:
    with read_session(session) as reader:
        return reader.profile()[0].f_max

"""Importing demonstration CSVs into a session (``rlfd record --from-csv``)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rlfd_cli import console
from rlfd_cli.errors import InputError
from rlfd_cli.files.csv_trials import UNITS, Trial, data_line, read_trial_csv
from rlfd_cli.files.profile import LoadedProfile
from rlfd_cli.files.session import read_session
from rlfd_cli.files.session_store import SessionWriter
from rlfd_cli.files.spec import DEMONSTRATIONS
from rlfd_cli.files.task import LoadedTask, task_from_text
from rlfd_cli.files.writer import add_trial, ensure_profile, ensure_task
from rlfd_cli.task.model import Task
from rlfd_cli.workflow.recording import check_task_matches
from rlfd_cli.workflow.sessions import (
    check_profile_matches,
    patient_for_new_session,
)

#: m: how far from the task's start A a trial may begin before it is flagged (a handle placed
#: by hand at A; farther usually means wrong units, wrong columns or another task).
START_TOLERANCE = 0.02


@dataclass(frozen=True)
class ImportedTrial:
    name: str
    source: str
    n_samples: int
    duration: float
    sample_rate_hz: float
    warnings: list[str] = field(default_factory=list)


def task_flags(trial: Trial, path: Path, task: Task, position: np.ndarray | None = None
               ) -> list[str]:
    """What looks wrong about ``trial`` (or its ``position`` (N, 2) m read another way) on
    ``task``: a start far from A, samples outside the workspace. Each message names the file
    (and the line of the first sample outside)."""
    position = trial.position if position is None else position
    flags = []
    start = np.asarray(task.start, dtype=float)
    distance = float(np.hypot(*(position[0] - start)))
    if distance > START_TOLERANCE:
        x1, x2 = position[0]
        flags.append(f"{path}: starts at ({x1:g}, {x2:g}) m, {distance * 1000:.0f} mm from the "
                     f"start A ({start[0]:g}, {start[1]:g}) m of task {task.task_id} (more "
                     f"than {START_TOLERANCE * 1000:.0f} mm); check --units and --columns")
    bounds = task.workspace.bounds
    outside = ((position < bounds[:, 0]) | (position > bounds[:, 1])).any(axis=1)
    if outside.any():
        i = int(np.argmax(outside))
        x1, x2 = position[i]
        flags.append(f"{path}:{data_line(path, i)}: leaves the workspace of task "
                     f"{task.task_id} ({task.workspace.describe()}) at ({x1:g}, {x2:g}) m, "
                     f"{int(outside.sum())} sample(s) outside")
    return flags


#: A step of the time column this many times its median, and at least GAP_MIN_S, is samples
#: missing, not a pause (a pause is still sampled): 20 steps, and 0.1 s, in which a reaching
#: hand moves some 25 mm at 0.25 m/s.
GAP_STEPS, GAP_MIN_S = 20.0, 0.1


def time_gap_flags(trial: Trial, path: Path) -> list[str]:
    """The longest stretch without samples, when samples are missing there (GAP_STEPS):
    the trial's timing (its pace, its duration) then counts that stretch, and the alignment
    and fit read a straight line across it."""
    steps = np.diff(trial.t)
    i = int(np.argmax(steps))
    usual = float(np.median(steps))
    if steps[i] < max(GAP_STEPS * usual, GAP_MIN_S):
        return []
    return [f"{path}:{data_line(path, i + 1)}: no samples for {float(steps[i]):.3g} s (t = "
            f"{float(trial.t[i]):g} s to {float(trial.t[i + 1]):g} s; the usual step is "
            f"{usual:.3g} s): samples are missing there, and the trial's timing (its "
            f"{float(trial.t[-1] - trial.t[0]):.3g} s) includes the gap"]


def refuse_wrong_unit(trial: Trial, path: Path, task: Task, units: str) -> None:
    """Refuse a trial flagged on ``task`` in ``units`` that another unit would clear (starts
    near A and stays in the workspace): the file's unit is then wrong, and importing it would
    give a trial scaled 10 or 100 times (InputError naming the unit that fits)."""
    flags = task_flags(trial, path, task)
    if not flags:
        return
    raw = trial.position * UNITS[units]
    for other, divisor in UNITS.items():
        if other != units and not task_flags(trial, path, task, raw / divisor):
            what = flags[0].split(": ", 1)[1].split("; check --units")[0]
            raise InputError(
                f"read in {units}, the trial {what}; read in {other} it starts within "
                f"{START_TOLERANCE * 1000:.0f} mm of A and stays inside the workspace: give "
                f"--units {other} (nothing written)", path=path)


def _known_task(session: Path, task: LoadedTask | None) -> Task | None:
    """The task to check against: --task (which must be the session's, if it has one), or
    the one the session holds."""
    if task is not None:
        check_task_matches(session, task)
        return task.task
    if not session.exists():
        return None
    with read_session(session) as reader:
        text = reader.task_text()
    return None if text is None else task_from_text(text, f"{session}:/task/yaml")


def import_csv_trials(session: Path, csv_files: list[Path], profile: LoadedProfile | None,
                      argv: list[str], *, units: str = "m",
                      columns: Mapping[str, str] | None = None,
                      task: LoadedTask | None = None,
                      strict: bool = False) -> list[ImportedTrial]:
    """Validate every CSV first, then add them all in one atomic commit.

    A file already in the session (same bytes) is refused, as is the same file twice.
    A trial with samples missing (:func:`time_gap_flags`) is flagged, and with a task
    (``task``, stored in the session if it has none, or the session's) one that starts far
    from A or leaves the workspace: a warning, or with ``strict`` an error. Nothing is
    written unless every file is accepted.
    """
    trials: list[Trial] = [read_trial_csv(path, units=units, columns=columns)
                           for path in csv_files]
    seen: dict[str, str] = {}
    for trial, path in zip(trials, csv_files, strict=True):
        if trial.sha256 in seen:
            raise InputError(f"same content as {seen[trial.sha256]} given in this command",
                             path=path)
        seen[trial.sha256] = str(path)
    with SessionWriter(session, argv) as writer:  # the session is read under the lock
        known = _known_task(session, task)
        if strict and known is None:
            raise InputError("--strict goes with a task (--task TASK.yaml, or the session's): "
                             "this session has none, so it would check nothing; nothing "
                             "written")
        if known is not None:
            for trial, path in zip(trials, csv_files, strict=True):
                refuse_wrong_unit(trial, path, known, units)
        elif units != "m":
            console.warn(f"positions read in {units} were not checked against a task (none "
                         "given or stored): give --task T.yaml, which catches a wrong unit")
        flags = {path: time_gap_flags(trial, path) + (task_flags(trial, path, known)
                                                      if known else [])
                 for trial, path in zip(trials, csv_files, strict=True)}
        if strict:
            for found in flags.values():
                if found:
                    raise InputError(f"{found[0]}; refused (--strict): nothing written")
        check_profile_matches(writer, profile)
        if writer.exists:
            _refuse_already_recorded(session, trials, csv_files)
        patient = patient_for_new_session(writer, profile)
        imported = []
        names = ", ".join(p.name for p in csv_files)
        with writer.change("record", f"imported {len(trials)} trial(s) from CSV: {names}",
                           patient_id=patient) as h5:
            ensure_profile(h5, profile, str(session))
            if task is not None:
                ensure_task(h5, task, str(session))
            for trial, path in zip(trials, csv_files, strict=True):
                name = add_trial(h5, DEMONSTRATIONS, trial.t, trial.position, trial.force, {
                    "source": f"csv:{trial.source}",
                    "source_sha256": trial.sha256,
                    "kind": "demonstration",
                    "csv_reading": trial.reading,
                    "import_warnings": flags[path],
                })
                imported.append(ImportedTrial(name, trial.source, len(trial.t),
                                              float(trial.t[-1] - trial.t[0]),
                                              trial.sample_rate_hz, flags[path]))
    for found in flags.values():
        for flag in found:
            console.warn(flag)
    return imported


def _refuse_already_recorded(session: Path, trials: list[Trial], paths: list[Path]) -> None:
    with read_session(session) as reader:
        known = {}
        for kind in (DEMONSTRATIONS,):
            for name in reader.trial_names(kind):
                digest = reader.h5[f"{kind}/{name}"].attrs.get("source_sha256")
                if digest is not None:
                    known[str(digest)] = name
    for trial, path in zip(trials, paths, strict=True):
        if trial.sha256 in known:
            raise InputError(f"already recorded in {session} as {known[trial.sha256]} "
                             "(same content); nothing written", path=path)

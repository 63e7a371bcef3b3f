"""``rlfd record``: add trials to a session (created if new): simulated, or from CSV."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from rlfd_cli import console
from rlfd_cli.errors import InputError
from rlfd_cli.options import bounded, chosen, goes_with

if TYPE_CHECKING:
    from rlfd_cli.workflow.recording import RecordedTrial


def record(
    ctx: typer.Context,
    session_name: Annotated[
        str,
        typer.Argument(
            help="Session file (.h5); created if it does not exist.",
            show_default=False,
            metavar="SESSION",
        ),
    ],
    profile: Annotated[
        Path | None,
        typer.Option(
            "--profile",
            "-p",
            metavar="PROFILE.yaml",
            help="Patient profile YAML (required for a new session).",
        ),
    ] = None,
    task: Annotated[
        Path | None,
        typer.Option(
            "--task",
            metavar="TASK.yaml",
            help="Task YAML: simulate trials on it with the simulated robot (1 kHz). With "
            "--from-csv: check the imported trials against it (start near A, inside the "
            "workspace) and store it in the session.",
        ),
    ] = None,
    trials: Annotated[
        int,
        bounded("record", "--trials", metavar="N", help="Number of simulated trials."),
    ] = 5,
    seed: Annotated[
        int, bounded("record", "--seed", metavar="S",
                          help="Random seed of the simulated people.")
    ] = 0,
    unassisted: Annotated[
        bool,
        typer.Option(
            "--unassisted",
            help="Simulate the patient alone (no therapist, robot transparent) "
            "instead of cooperative demonstrations.",
        ),
    ] = False,
    from_csv: Annotated[
        list[Path] | None,
        typer.Option(
            "--from-csv",
            metavar="FILE.csv",
            help="Import a trial from CSV with a header row and columns t,x1,x2[,f1,f2] in "
            "s, m, N, separated by ',', ';' or tab (decimal commas with ';' or tab). Repeat "
            "for several trials.",
        ),
    ] = None,
    continue_from: Annotated[
        Path | None,
        typer.Option(
            "--continue-from",
            metavar="PREVIOUS.h5",
            help="Start SESSION (new) as the next session of PREVIOUS's patient: copy its "
            "profile, task, demonstrations and current (adapted) model. With --task, "
            "trials are then recorded too.",
        ),
    ] = None,
    units: Annotated[
        str | None,
        chosen(
            "record", "--units",
            help="With --from-csv: the unit of the position columns x1,x2 (stored in m). "
            "[default: m]",
            show_default=False,
        ),
    ] = None,
    columns: Annotated[
        str | None,
        typer.Option(
            "--columns",
            metavar="NAME=COL,...",
            help="With --from-csv: map the file's header names to rlfd's columns, e.g. "
            "--columns time=t,x=x1,y=x2 (COL is t, x1, x2, f1 or f2, or - to ignore a "
            "column; names are case-insensitive; '=-' ignores a column with no name, "
            "e.g. pandas' index; quote a name that holds a comma: '\"x, mm\"=x1').",
        ),
    ] = None,
    strict: Annotated[
        bool,
        typer.Option(
            "--strict",
            help="With --from-csv: refuse (exit 2, nothing written) a trial that does not "
            "start within 20 mm of the task's start A or leaves its workspace, instead of "
            "warning (the task of --task or the session's).",
        ),
    ] = False,
    robot: Annotated[
        str | None,
        typer.Option("--robot", metavar="udp://HOST:PORT",
                     help="With --task: record each trial from this robot over the UDP link "
                     "(docs/robot-link.md), the robot transparent, instead of simulating; "
                     "a protective stop keeps the trial and exits 7."),
    ] = None,
    duration: Annotated[
        float | None,
        bounded("record", "--duration", metavar="S",
                     help="With --robot: length of each trial [s] (default: the task's "
                     "movement time + 1 s)."),
    ] = None,
    json_output: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Record demonstration trials into SESSION.

    With --task, simulated trials (therapist and patient together, or --unassisted the
    patient alone) are recorded at 1 kHz: t [s], position [m], force [N]. Each trial is
    committed as soon as it is done. With --from-csv, trials are imported; every CSV is
    checked first and nothing is written if any is invalid. When the task is known (--task,
    or the session's), a trial that does not start near A or leaves the workspace is
    flagged with a warning (--strict: refused). Trials are appended, never
    overwritten: demonstrations are named demo_001, demo_002, ..., patient-alone trials
    alone_001, ... (a version-1 session keeps its trial_001, ... naming).
    """
    from rlfd_cli.files.profile import load_profile
    from rlfd_cli.files.session_store import new_session_path

    session = new_session_path(session_name)
    if not session.name.lower().endswith(".h5") and not session.exists():  # as *.h5 finds
        console.warn(f"{session}: a session's name should end in .h5; rlfd report DIR and "
                     "rlfd history DIR look for *.h5 and will not find this one")
    if continue_from is not None:
        from rlfd_cli.workflow.adapting import continue_session

        if from_csv or profile is not None:
            raise InputError("--continue-from takes the profile from PREVIOUS.h5 and goes "
                             "with --task only (not --profile or --from-csv)")
        if task is None:  # before anything is made: without --task no trial is recorded
            goes_with(ctx, ("trials", "seed", "unassisted", "robot", "duration"),
                      "--task (trials recorded on it), not --continue-from alone")
        made = continue_session(session, continue_from, console.COMMAND_LINE)
        if task is None:
            if json_output:
                console.emit_json(made)
            else:
                console.out(f"{session}: next session of patient {made['patient_id']}, from "
                            f"{continue_from} (model {made['fit_id']}"
                            f"{', adapted' if made['adapted'] else ''})")
            return
    if task is None and not from_csv:
        raise InputError("give either --task TASK.yaml (simulate) or --from-csv FILE (import)")
    if not from_csv:
        goes_with(ctx, ("units", "columns", "strict"), "--from-csv (imported trials)")
    else:
        goes_with(ctx, ("robot", "duration", "trials", "seed", "unassisted"),
                  "--task (simulated or recorded trials), not --from-csv (imported trials)")
    if robot is None:
        goes_with(ctx, ("duration",), "--robot (simulated trials have their own length)")
    loaded = load_profile(profile) if profile is not None else None
    if from_csv:
        from rlfd_cli.files.csv_trials import parse_columns
        from rlfd_cli.files.task import load_task
        from rlfd_cli.workflow.importing import import_csv_trials

        mapping = parse_columns(columns) if columns is not None else None
        imported = import_csv_trials(session, list(from_csv), loaded, console.COMMAND_LINE,
                                     units=units or "m", columns=mapping,
                                     task=load_task(task) if task else None, strict=strict)
        if json_output:
            console.emit_json({"session": str(session), "trials": [vars(t) for t in imported]})
            return
        for trial in imported:
            console.out(
                f"{session}: {trial.name} <- {trial.source}: {trial.n_samples} samples,"
                f" {trial.duration:.2f} s at {trial.sample_rate_hz:.0f} Hz"
            )
        return

    from rlfd_cli.commands.assist import robot_address
    from rlfd_cli.files.task import load_task
    from rlfd_cli.workflow.recording import record_simulated

    assert task is not None  # refused above unless --from-csv, which has returned
    loaded_task = load_task(task)
    what = "patient-alone" if unassisted else "demonstration"
    drawn = f"from {robot}" if robot else f"seed {seed}"  # a robot's trial draws nothing
    recorded = record_simulated(
        session,
        loaded,
        loaded_task,
        trials=trials,
        seed=seed,
        unassisted=unassisted,
        argv=console.COMMAND_LINE,
        progress=lambda items, n: console.progress(
            items, n, f"recording {what} trials" if robot else f"simulating {what} trials"),
        robot=robot_address(robot),
        duration=duration,
    )
    if json_output:
        console.emit_json({"session": str(session), "trials": [vars(t) for t in recorded]})
        return
    for r in recorded:
        console.out(
            f"{session}: {r.name} ({what}, {drawn}, run {r.run_index}): "
            f"{r.duration:.2f} s, {r.n_samples} samples; {trial_verdict(r)}"
        )


def trial_verdict(r: RecordedTrial) -> str:
    """How a recorded trial went, as its stored outcome says: "reached B" only for a trial
    that did so and stayed in the workspace (leaving it is not counted against success, so
    it is said beside it)."""
    if r.success and not r.left_workspace:
        return "reached B"
    left = "left the workspace" if r.left_workspace else ""
    if r.success:
        return f"reached B but {left}"
    return ", ".join(part for part in (left, f"{r.collisions} collision(s)",
                                       f"{r.final_distance * 1000:.0f} mm from B") if part)

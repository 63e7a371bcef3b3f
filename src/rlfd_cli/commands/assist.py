"""``rlfd assist``: simulated patient runs assisted by the TNVIC, stored in the session."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from rlfd_cli import console
from rlfd_cli.errors import RunCollidedError, RunStoppedError
from rlfd_cli.options import (
    ReferenceOption,
    TankFlag,
    TankMax,
    bounded,
    goes_with,
)


def assist(
    ctx: typer.Context,
    session: Annotated[
        Path,
        typer.Argument(
            help="Session file (.h5) with a fitted model.", show_default=False, metavar="SESSION"
        ),
    ],
    trials: Annotated[
        int, bounded("assist", "--trials", metavar="N", help="Number of assisted runs.")
    ] = 3,
    seed: Annotated[
        int,
        bounded("assist", "--seed", metavar="S",
                     help="Random seed of the simulated patient."),
    ] = 0,
    worst_case: Annotated[
        bool,
        typer.Option(
            "--worst-case",
            help="Instead of the patient, push with a constant force of magnitude "
            "f_max [N] in each of the four diagonal tangent/normal directions (Fig. 10).",
        ),
    ] = False,
    max_speed: Annotated[
        float | None,
        bounded(
            "assist", "--max-speed", metavar="M_PER_S",
            help="Commanded-speed limit [m/s] (default: the passing check's, else 0.5)."
        ),
    ] = None,
    stiffness_rise_limit: Annotated[
        float | None,
        bounded(
            "assist", "--stiffness-rise-limit",
            metavar="N_PER_M_S",
            help="Limit on how fast stiffness may rise "
            "[N/m/s]; the schedule then rises early, before a gap. Default: off (the paper).",
        ),
    ] = None,
    force_trip: Annotated[
        float | None,
        bounded(
            "assist", "--force-trip",
            metavar="N",
            help="Protective stop above this measured force [N] (default: the passing "
            "check's, else 2.5 x f_max).",
        ),
    ] = None,
    task: Annotated[
        Path | None,
        typer.Option(
            "--task",
            metavar="TASK.yaml",
            help="Assist on this layout (task YAML; lengths m). A task-parameterised "
            "model (fit --task-parameterised) reproduces its schedule for it, stored with "
            "the runs under /layouts; a plain model runs its own schedule, learnt on the "
            "session's layout, unchanged (a note says so). Needed for sessions imported "
            "from CSV without a task.",
        ),
    ] = None,
    one_by_one: Annotated[
        bool,
        typer.Option(
            "--one-by-one",
            help="Simulate runs one after the other on floats, never side by side as "
            "arrays (by default side by side only when there are enough runs for it to "
            "be faster). The results are the same bit for bit.",
        ),
    ] = False,
    tank: TankFlag = False,
    tank_max: TankMax = 0.5,
    unchecked: Annotated[
        bool,
        typer.Option("--unchecked", help="Run although the model has no passing rlfd check "
                     "of these settings on this layout (the safety gate would exit 8); "
                     "recorded in the audit and with every run."),
    ] = False,
    reference: ReferenceOption = "progress",
    patient_pace: Annotated[
        float,
        bounded(
            "assist", "--patient-pace", metavar="F",
            help="The simulated patient intends to move F times the demonstrated pace "
            "(movement time / F) [1].",
        ),
    ] = 1.0,
    robot: Annotated[
        str | None,
        typer.Option("--robot", metavar="udp://HOST:PORT",
                     help="Drive this robot over the UDP link (docs/robot-link.md) instead "
                     "of the simulator, one run at a time; a protective stop (exit 7) ends "
                     "the command."),
    ] = None,
    json_output: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Assist a patient with the TNVIC: simulated, or at a robot (--robot).

    Runs at 1 kHz; each run goes into SESSION under /assistance/<run> with its outcome and
    safety events.

    The controller runs through the demonstrated schedule (read at the clock, or at the
    hand's progress: --reference), then holds the final target for 1 s. Prints one line
    per run, with the handle's smallest clearance to each wall [mm], then the tally. Exit
    code 7 when a run ended with a protective stop or without a valid final position (the
    runs are stored all the same).

    Safety gate: runs only with a passing `rlfd check` of this model on this layout whose
    tested settings (speed limit, force trip, stiffness-rise limit, floor, tank, k_max,
    handle radius, reference, worst-case pushes) are at least as strict as the run's; a
    setting not given is the check's (its tuned settings run). Otherwise exit 8 naming the
    setting and the check (--unchecked: run anyway, recorded).
    Exit 0; 7 when a run ended in a protective stop (wins over 9); 9 when a run touched a
    wall (the runs are stored either way); 8 refused by the safety gate.
    """
    from rlfd_cli.control.energy import TankSettings
    from rlfd_cli.workflow.assisting import AssistOptions, assist_session

    if worst_case:
        goes_with(ctx, ("trials", "patient_pace"), "the simulated patient, not --worst-case "
                  "(which makes its 4 runs, one push per diagonal, without a patient)")
    if not tank:
        goes_with(ctx, ("tank_max",), "--tank (the energy tank it sizes)")
    loaded_task = None
    if task is not None:
        from rlfd_cli.files.task import load_task

        loaded_task = load_task(task)
    options = AssistOptions(
        trials=trials,
        seed=seed,
        worst_case=worst_case,
        max_speed=max_speed,
        stiffness_rise_limit=stiffness_rise_limit,
        force_trip=force_trip,
        side_by_side=False if one_by_one else None,
        tank=TankSettings(enabled=True, t_max=tank_max) if tank else None,
        unchecked=unchecked,
        reference=reference,
        patient_pace=patient_pace,
        robot=robot_address(robot),
    )
    summaries = assist_session(
        session,
        options,
        console.COMMAND_LINE,
        task_override=loaded_task,
        progress=lambda items, n: console.progress(items, n, "storing runs"),
    )
    if json_output:
        console.emit_json({"session": str(session), "runs": [vars(s) for s in summaries],
                           "tally": tally(summaries)})
    else:
        for s in summaries:
            console.out(f"{session}: {run_line(s)}")
            console.detail(f"  {s.name}: {s.n_events} safety event(s) stored with the run")
        console.out(f"{session}: {format_tally(tally(summaries))}")
    check_runs_ended_cleanly(summaries, session)


def robot_address(text: str | None) -> str | None:
    """``--robot``'s udp://HOST:PORT, checked (exit 2 naming the option otherwise)."""
    if text is None:
        return None
    import socket

    from rlfd_cli.errors import InputError
    from rlfd_cli.robot.protocol import parse_address

    try:
        host, _ = parse_address(text)
        socket.gethostbyname(host)
    except ValueError as exc:
        raise InputError(f"--robot: {exc}") from None
    except OSError as exc:
        raise InputError(f"--robot: cannot resolve the host of {text!r}: "
                         f"{exc.strerror or exc}") from None
    return text


def run_line(s) -> str:
    """One run: verdict, collisions, goal and distance ("unknown" when not finite), stop."""
    from rlfd_cli.workflow.summary import format_clearance

    verdict = "SUCCESS" if s.success else "FAILED "
    if math.isfinite(s.final_distance):
        where = f" ({s.final_distance * 1000:.1f} mm from B)"
    else:
        where = " (final position unknown)"
    stop = "" if s.stop_reason == "none" else f", protective stop: {s.stop_reason}"
    return (f"{s.name} {verdict} {s.label}: collisions {s.collisions}, goal "
            f"{'reached' if s.goal_reached else 'missed'}{where}{stop}"
            f"{format_clearance(s.min_clearance)}")


def tally(summaries) -> dict:
    """How many runs reached B, the wall collisions and protective stops, in numbers."""
    return {"runs": len(summaries),
            "reached_b": sum(bool(s.goal_reached) for s in summaries),
            "without_collision": sum(s.collisions == 0 for s in summaries),
            "collisions": sum(int(s.collisions) for s in summaries),
            "protective_stops": sum(s.stop_reason != "none" for s in summaries),
            "unknown_final_position": sum(not math.isfinite(s.final_distance)
                                          for s in summaries)}


def format_tally(t: dict) -> str:
    """E.g. "3/3 reached B, 0 collisions"; stops and unknown positions when there are any."""
    text = (f"{t['reached_b']}/{t['runs']} reached B, {t['collisions']} "
            f"collision{'s' if t['collisions'] != 1 else ''}")
    if t["protective_stops"]:
        text += f", {t['protective_stops']} protective stop(s)"
    if t["unknown_final_position"]:
        text += f", {t['unknown_final_position']} with no valid final position"
    return text


def check_runs_ended_cleanly(summaries, session: Path) -> None:
    stopped = [s.name for s in summaries if s.stop_reason != "none"]
    unknown = [s.name for s in summaries if not math.isfinite(s.final_distance)]
    if stopped or unknown:
        parts = []
        if stopped:
            parts.append(f"protective stop in {', '.join(stopped)}")
        if unknown:
            parts.append(f"no valid final position in {', '.join(unknown)}")
        raise RunStoppedError("; ".join(parts) + " (the runs are stored; see rlfd inspect)",
                              path=session)
    collided = [s.name for s in summaries if s.collisions > 0]
    if collided:
        raise RunCollidedError(
            f"touched a wall in {', '.join(collided)} (the runs are stored; see rlfd inspect; "
            f"check the model again: rlfd check {console.shell_word(session)} --tune)",
            path=session)

"""``rlfd assist``: simulated patient runs assisted by the TNVIC, stored in the session."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rlfd_cli import console


def assist(
    session: Annotated[
        Path,
        typer.Argument(
            help="Session file (.h5) with a fitted model.", show_default=False, metavar="SESSION"
        ),
    ],
    trials: Annotated[
        int, typer.Option("--trials", metavar="N", min=1, max=1000, help="Number of assisted runs.")
    ] = 3,
    seed: Annotated[
        int,
        typer.Option("--seed", metavar="S", min=0, help="Random seed of the simulated patient."),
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
        float,
        typer.Option(
            "--max-speed", metavar="M_PER_S", min=0.01, max=5.0, help="Commanded-speed limit [m/s]."
        ),
    ] = 0.5,
    stiffness_rise_limit: Annotated[
        float | None,
        typer.Option(
            "--stiffness-rise-limit",
            metavar="N_PER_M_S",
            min=1.0,
            help="Limit on how fast stiffness may rise "
            "[N/m/s]; the schedule then rises early, before a gap. Default: off (the paper).",
        ),
    ] = None,
    force_trip: Annotated[
        float | None,
        typer.Option(
            "--force-trip",
            metavar="N",
            min=0.1,
            help="Protective stop above this measured force [N] (default 2.5 x f_max).",
        ),
    ] = None,
    task: Annotated[
        Path | None,
        typer.Option(
            "--task",
            metavar="TASK.yaml",
            help="Task YAML, for sessions imported from CSV (which have none).",
        ),
    ] = None,
    one_by_one: Annotated[
        bool,
        typer.Option(
            "--one-by-one",
            help="Simulate runs one after the other instead of side by side as "
            "arrays (same results, slower).",
        ),
    ] = False,
    tank: Annotated[
        bool,
        typer.Option("--tank", help="Energy tank (Ferraguti et al. 2013): stiffness rises only "
                     "as far as the energy stored by the dampers allows."),
    ] = False,
    tank_max: Annotated[
        float, typer.Option("--tank-max", metavar="J", min=0.002, max=100.0,
                            help="Energy tank capacity [J].")
    ] = 0.5,
    require_check: Annotated[
        bool,
        typer.Option("--require-check", help="Refuse (exit 7) unless the model has a passing "
                     "rlfd check; by default assist only warns."),
    ] = False,
    json_output: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Assist a simulated patient with the TNVIC.

    Runs at 1 kHz; each run goes into SESSION under /assistance/<run> with its outcome and
    safety events.

    The controller runs while t is within the demonstrated time, then holds the final target
    for 1 s. Prints one line per run, with the handle's smallest clearance to each wall [mm].

    A model without a passing `rlfd check` gets a warning (--require-check: refusal); a
    passing check's tuned settings (stiffness-rise limit, floor, tank) are used.
    """
    from rlfd_cli.control.energy import TankSettings
    from rlfd_cli.workflow.assisting import AssistOptions, assist_session
    from rlfd_cli.workflow.summary import format_clearance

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
        side_by_side=not one_by_one,
        tank=TankSettings(enabled=True, t_max=tank_max) if tank else None,
        require_check=require_check,
    )
    summaries = assist_session(
        session,
        options,
        console.COMMAND_LINE,
        task_override=loaded_task,
        progress=lambda items, n: console.progress(items, n, "storing runs"),
    )
    if json_output:
        console.emit_json({"session": str(session), "runs": [vars(s) for s in summaries]})
        return
    for s in summaries:
        verdict = "SUCCESS" if s.success else "FAILED "
        detail = (
            f"collisions {s.collisions}, goal {'reached' if s.goal_reached else 'missed'}"
            f" ({s.final_distance * 1000:.1f} mm from B)"
        )
        stop = "" if s.stop_reason == "none" else f", protective stop: {s.stop_reason}"
        console.out(f"{session}: {s.name} {verdict} {s.label}: {detail}{stop}"
                    f"{format_clearance(s.min_clearance)}")

"""``rlfd check``: a Monte Carlo safety check of the session's model, stored with it."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rlfd_cli import console
from rlfd_cli.options import ReferenceOption, TankFlag, TankMax, bounded, goes_with

#: Below this share of runs reaching B a passed check is said to verify little (issue 18's
#: "the goal reached in >= 90 % of runs").
GOAL_RATE_EXPECTED = 0.9
#: The options of a new check, which --replay (run K as the latest check ran it) ignores.
REPLAY_IGNORES = ("runs", "seed", "max_collision_probability", "tune", "stiffness_rise_limit",
                  "floor_factor", "max_speed", "force_trip", "tank", "tank_max", "workers",
                  "reference")


def check(
    ctx: typer.Context,
    session: Annotated[
        Path,
        typer.Argument(help="Session file (.h5) with a fitted model.", show_default=False,
                       metavar="SESSION"),
    ],
    runs: Annotated[
        int, bounded("check", "--runs", metavar="N",
                          help="Number of simulated runs.")
    ] = 1000,
    seed: Annotated[
        int, bounded("check", "--seed", metavar="S",
                          help="Random seed: run k draws from default_rng([S, k]).")
    ] = 0,
    max_collision_probability: Annotated[
        float, bounded("check", "--max-collision-probability", metavar="P",
                            help="Pass when the share of runs that collide is at most P "
                            "(default 0: no collision in N runs).")
    ] = 0.0,
    tune: Annotated[
        bool, typer.Option("--tune", help="Search the safety settings that make the model "
                           "pass, smallest change first (stiffness-rise limit, then a "
                           "stiffness floor where clearance is short); store what passed.")
    ] = False,
    stiffness_rise_limit: Annotated[
        float | None, bounded("check", "--stiffness-rise-limit", metavar="N_PER_M_S",
                                   help="Check with this stiffness-rise limit [N/m/s].")
    ] = None,
    floor_factor: Annotated[
        float | None, bounded("check", "--floor-factor", metavar="GAMMA",
                                   help="Check with the stiffness floor k >= GAMMA f_max / "
                                   "clearance of the mean path [1]; every run has it at "
                                   "GAMMA = 1 (the wall floor: a full push stays off the "
                                   "walls), so GAMMA > 1 is a tuning.")
    ] = None,
    max_speed: Annotated[
        float, bounded("check", "--max-speed", metavar="M_PER_S",
                       help="Check with this commanded-speed limit [m/s] (assist's default).")
    ] = 0.5,
    force_trip: Annotated[
        float | None, bounded("check", "--force-trip", metavar="N",
                              help="Check with this protective-stop force [N] (default "
                              "2.5 x f_max, as assist).")
    ] = None,
    tank: TankFlag = False,
    tank_max: TankMax = 0.5,
    replay: Annotated[
        int | None, bounded("check", "--replay", metavar="K",
                                 help="Simulate run K of the latest check again, alone, and "
                                 "store it as an assisted run (mode check_replay).")
    ] = None,
    task: Annotated[
        Path | None, typer.Option("--task", metavar="TASK.yaml",
                                  help="Check on this layout (task YAML; lengths m): "
                                  "a task-parameterised model's schedule reproduced for it "
                                  "(assist --task finds the check), a plain model's own. "
                                  "Needed for sessions imported from CSV.")
    ] = None,
    workers: Annotated[
        int | None, bounded("check", "--workers", metavar="W",
                                 help="Processes (default: both cores).")
    ] = None,
    reference: ReferenceOption = "progress",
    json_output: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Check the session's model in N simulated runs: pushes up to f_max [N] in any
    direction (tangent-normal or world frame; constant, square or sine 0.2-5 Hz, random
    onsets) with tremor and sensor noise, the paper's 4 diagonals and the simulated patient.

    Reports the collision probability with a 95% Wilson interval (overall and per gap), the
    goal rate, clearance percentiles (m in --json and the session, shown in mm), the
    largest deviation [sigma], an energy audit and
    where dk/dt breaks the Kronander-Billard stability condition. Stored under /checks with
    its settings (reference included: rlfd assist counts a check only for its reference).
    Exit 0 when it passes, 8 when the model fails.
    """
    from rlfd_cli.control.energy import TankSettings
    from rlfd_cli.control.tuning import Tuning
    from rlfd_cli.errors import CheckFailedError
    from rlfd_cli.workflow.check_replay import replay as replay_run
    from rlfd_cli.workflow.checking import (
        CheckOptions,
        check_session,
        default_workers,
    )

    if replay is not None:  # run K as the check ran it: only its layout (--task) is asked
        goes_with(ctx, REPLAY_IGNORES, "a new check, not --replay (which simulates run K "
                  "of the latest check again, with that check's settings)")
    if not tank:
        goes_with(ctx, ("tank_max",), "--tank (the energy tank it sizes)")
    loaded_task = None
    if task is not None:
        from rlfd_cli.files.task import load_task

        loaded_task = load_task(task)
    if replay is not None:
        doc = replay_run(session, replay, console.COMMAND_LINE, task_override=loaded_task)
        if json_output:
            console.emit_json(doc)
            return
        before = doc["check_min_clearance_m"]
        clear = ", ".join(f"{g} {v * 1000:.2f} mm (check: {before[g] * 1000:.2f})"
                          for g, v in doc["min_clearance_m"].items())
        console.out(f"{session}: {doc['run']} replays run {replay} of {doc['check']}: "
                    f"{doc['description']}: collisions {doc['collisions']}, goal "
                    f"{'reached' if doc['goal_reached'] else 'missed'}; clearance {clear}")
        return
    options = CheckOptions(
        runs=runs, seed=seed, max_collision_probability=max_collision_probability,
        tank=TankSettings(enabled=tank, t_max=tank_max),
        tuning=Tuning(stiffness_rise_limit, floor_factor), max_speed=max_speed,
        force_trip=force_trip, workers=workers or default_workers(), reference=reference)
    outcome = check_session(session, options, console.COMMAND_LINE, tune=tune,
                            task_override=loaded_task,
                            progress=lambda items, n: console.progress(items, n, "simulating"),
                            report=console.note if tune else (lambda line: None))
    doc = outcome.doc
    if json_output:
        console.emit_json(doc)
    else:
        from rlfd_cli.workflow.summary import format_check

        console.out(f"{session}: {doc['check']}")
        console.out(format_check(doc))
    if doc["passed"] and doc["goal_rate"] < GOAL_RATE_EXPECTED:
        limits = (doc.get("settings") or {}).get("limits") or {}
        console.warn(
            f"{session}: passed on collisions, but only {doc['goal_rate']:.0%} of the runs "
            f"reached B ({doc.get('protective_stops', 0)} of {doc['runs']} ended in a "
            f"protective stop): the check says little about the assistance; look at its "
            f"settings (force trip {limits.get('force_trip', 0):g} N, speed limit "
            f"{limits.get('max_speed', 0):g} m/s), which assist then uses")
    if not doc["passed"]:
        from rlfd_cli.control.tuning import capacity_problems

        setup = outcome.setup
        beyond = capacity_problems(setup.task, setup.schedule.f_max, setup.schedule.k_max,
                                   setup.schedule)
        step = (beyond[0] if beyond
                else "record more demonstrations (rlfd record), fit again and check again"
                if tune
                else f"try rlfd check {console.shell_word(session)} --tune (safer settings, "
                "smallest change first), "
                "or record more demonstrations and fit again")
        raise CheckFailedError(
            f"{doc['collisions']} of {doc['runs']} runs collided (probability "
            f"{doc['collision_probability']:.4f} > {max_collision_probability:g}); next: "
            f"{step}", path=session)

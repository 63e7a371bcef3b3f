"""``rlfd layouts``: a family of layouts of a task (gaps moved, turned, resized) as task
files."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rlfd_cli import console
from rlfd_cli.options import bounded


def layouts(
    task: Annotated[
        Path, typer.Argument(help="Base task YAML.", show_default=False, metavar="TASK.yaml")
    ],
    out: Annotated[
        Path,
        typer.Option("--out", "-o", metavar="DIR", show_default=False,
                     help="Folder for the layout files (created if needed)."),
    ],
    count: Annotated[
        int, bounded("layouts", "--count", metavar="N",
                          help="Number of layouts: <task_id>-v01 .. -vN.")
    ] = 9,
    seed: Annotated[
        int, bounded("layouts", "--seed", metavar="S",
                          help="Random seed; layout k draws from default_rng([S, k]).")
    ] = 0,
    shift: Annotated[
        float, bounded("layouts", "--shift", metavar="M",
                            help="m: each gap's centre moves by up to this much along the "
                            "path and, independently, across it (along its wall).")
    ] = 0.02,
    rotate: Annotated[
        float, bounded("layouts", "--rotate", metavar="DEG",
                            help="deg: each wall turns by up to this much about its gap's "
                            "centre.")
    ] = 10.0,
    resize: Annotated[
        float, bounded("layouts", "--resize", metavar="FRACTION",
                            help="Each opening's width changes by up to this fraction "
                            "(0.2: 80% to 120% of the base width).")
    ] = 0.2,
    profile: Annotated[
        Path | None,
        typer.Option("--profile", metavar="PROFILE.yaml", show_default=False,
                     help="A patient profile: warn about each layout whose opening is too "
                     "narrow to hold a full push of its f_max [N] off the walls at its "
                     "k_max [N/m] (f_max / k_max [m] more than the clear half-opening): "
                     "every check on it will fail and assist will refuse it."),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Replace layout files that already exist.")
    ] = False,
    json_output: Annotated[
        bool, typer.Option("--json", help="Print the layouts written as JSON.")
    ] = False,
) -> None:
    """Write layouts of TASK: the same game with its gaps moved, turned and resized.

    Each layout DIR/<task_id>-v01.yaml, ... is a task file (rlfd record --task reads it)
    with its own task_id and a description of what moved; everything but the gaps'
    centres [m], wall angles [deg] and opening widths [m] is the base task's, and the gaps
    keep their names and order. Each change is drawn uniformly within the ranges, per gap;
    every layout is checked like any task file (gaps inside the workspace, room for the
    handle in each opening, A and B clear of the walls, walls that do not cross), and a
    draw that fails is drawn again. The same TASK, seed and ranges give the same files.
    Existing files are not replaced without --force (exit 2, nothing written). With
    --profile, a warning names each layout's gap that is too narrow for that patient's
    f_max and k_max (the files are written all the same). Beyond the
    default ranges the simulated therapist of rlfd record touches a wall on more of the
    layouts (record reports each trial's outcome).
    """
    from rlfd_cli.task.variants import VariantRanges
    from rlfd_cli.workflow.layouts import write_layouts

    doc = write_layouts(task, out, count=count, seed=seed,
                        ranges=VariantRanges(shift, rotate, resize), force=force,
                        profile_path=profile)
    for layout in doc["layouts"]:  # diagnostics on stderr, with --json too
        for problem in (layout.get("capacity") or {}).get("problems", []):
            console.warn(f"{layout['file']}: {problem}")
    if json_output:
        console.emit_json(doc)
        return
    for layout in doc["layouts"]:
        moves = "; ".join(
            f"{g['name']} {g['moved_along_m'] * 1000:+.1f}/{g['moved_across_m'] * 1000:+.1f} mm"
            f" along/across, {g['turned_deg']:+.1f} deg, width {g['width_m'] * 1000:.1f} mm"
            for g in layout["gaps"])
        console.out(f"{layout['file']}: {layout['task_id']}: {moves}")

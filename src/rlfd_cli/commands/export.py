"""``rlfd export``: a session's trials as CSV files (the format ``rlfd record --from-csv``
reads), for other tools."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rlfd_cli import console


def export(
    session: Annotated[
        Path, typer.Argument(help="Session file (.h5).", show_default=False, metavar="SESSION")
    ],
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            "-o",
            metavar="DIR",
            help="Folder for the CSV files (created if needed).",
            show_default=False,
        ),
    ],
    unassisted: Annotated[
        bool,
        typer.Option(
            "--unassisted", help="Export the patient-alone trials instead of the demonstrations."
        ),
    ] = False,
    assisted: Annotated[
        bool,
        typer.Option(
            "--assisted",
            help="Export the assisted and worst-case runs (rlfd assist) instead of the "
            "demonstrations: t, the handle position and the patient's measured force.",
        ),
    ] = False,
    measures: Annotated[
        bool,
        typer.Option("--measures", help="Also write measures-<kind>.csv: each file's reaching "
                     "measures (SI units, as rlfd report computes them)."),
    ] = False,
    json_output: Annotated[
        bool, typer.Option("--json", help="Print the files written as JSON (each with its "
                           "reaching measures, SI).")
    ] = False,
) -> None:
    """Write SESSION's trials (or runs) as CSV files.

    Each demonstration becomes <name>.csv (demo_001.csv, ...; alone_001.csv with
    --unassisted, run_001.csv with --assisted) with columns t,x1,x2[,f1,f2] in s, m, N,
    every value written exactly (up to 17 significant digits), so the files import back
    bit for bit with rlfd record --from-csv. The kinds never share a file name, so they
    can go into one folder: in a version-1 session, whose trials are all trial_<n>, the
    files are demo-trial_001.csv and alone-trial_001.csv. Existing files are never
    overwritten; an export that fails midway (disk full, Ctrl-C) leaves none of its files.

    With --measures, measures-<kind>.csv beside them: one row per file with the standard
    reaching measures (reaction time s, initial direction error rad, initial speed
    ratio, speed maxima, peak speed m/s, movement time s, path-length ratio, SPARC,
    LDLJ), as rlfd report computes them; an empty cell does not apply.
    """
    from rlfd_cli.workflow.exporting import export_session

    doc = export_session(session, out, unassisted=unassisted, assisted=assisted,
                         measures=measures)
    if json_output:
        console.emit_json(doc)
        return
    for row in doc["files"]:
        console.out(f"{row['file']}: {row['n_samples']} samples ({row['name']})")
    if doc["measures_file"]:
        console.out(f"{doc['measures_file']}: reaching measures of the "
                    f"{len(doc['files'])} file(s)")

"""``rlfd export``: a session's trials as CSV files (the format ``rlfd record --from-csv``
reads), for other tools."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rlfd_cli import console
from rlfd_cli.errors import InputError, StorageError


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
) -> None:
    """Write SESSION's trials as CSV files.

    Each demonstration becomes <trial>.csv with columns t,x1,x2[,f1,f2] in s, m, N, every
    value written exactly (up to 17 significant digits), so the files import back bit for
    bit. Existing files are never overwritten.
    """
    from rlfd_cli.files.atomic import write_atomic
    from rlfd_cli.files.csv_trials import trial_csv_text
    from rlfd_cli.files.identity import check_outputs
    from rlfd_cli.files.session import DEMONSTRATIONS, UNASSISTED, read_session

    kind = UNASSISTED if unassisted else DEMONSTRATIONS
    with read_session(session) as reader:
        trials = reader.trials(kind)
    if not trials:
        raise InputError(f"no {kind} trials to export", path=session)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StorageError(f"cannot create the folder: {exc.strerror}", path=out) from None
    targets = [out / f"{trial.name}.csv" for trial in trials]
    existing = [str(p) for p in targets if p.exists()]
    if existing:
        raise InputError(f"would overwrite {existing[0]}; choose an empty folder", path=out)
    check_outputs(targets, [session])
    for trial, target in zip(trials, targets, strict=True):
        write_atomic(target, trial_csv_text(trial.t, trial.position, trial.force).encode())
        console.out(f"{target}: {trial.t.shape[0]} samples ({trial.name})")

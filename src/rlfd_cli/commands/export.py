"""``rlfd export``: a session's trials as CSV files (the format ``rlfd record --from-csv``
reads), for other tools."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rlfd_cli import console
from rlfd_cli.errors import InputError, StorageError


def export_file_name(kind: str, name: str) -> str:
    """``<name>.csv``; a version-1 trial name (``trial_<n>``, the same in both kinds) gets
    its kind as a prefix, so exports of different kinds never clash."""
    from rlfd_cli.files.spec import LEGACY_TRIAL_STEM, TRIAL_STEMS

    if name.startswith(f"{LEGACY_TRIAL_STEM}_") and kind in TRIAL_STEMS:
        return f"{TRIAL_STEMS[kind]}-{name}.csv"
    return f"{name}.csv"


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
    json_output: Annotated[
        bool, typer.Option("--json", help="Print the files written as JSON.")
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
    """
    from rlfd_cli.files.atomic import write_atomic
    from rlfd_cli.files.csv_trials import trial_csv_text
    from rlfd_cli.files.identity import check_outputs
    from rlfd_cli.files.session import read_session
    from rlfd_cli.files.spec import DEMONSTRATIONS, UNASSISTED

    if unassisted and assisted:
        raise InputError("give at most one of --unassisted and --assisted")
    kind = "assisted" if assisted else UNASSISTED if unassisted else DEMONSTRATIONS
    with read_session(session) as reader:
        if assisted:
            items = [(run.name, run.arrays["t"], run.arrays["position"], run.arrays["force"],
                      run.attrs.get("mode")) for run in (reader.run(n)
                                                          for n in reader.run_names())]
        else:
            items = [(t.name, t.t, t.position, t.force, None) for t in reader.trials(kind)]
    if not items:
        what = "assisted runs" if assisted else f"{kind} trials"
        raise InputError(f"no {what} to export", path=session)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StorageError(f"cannot create the folder: {exc.strerror}", path=out) from None
    targets = [out / export_file_name(kind, name) for name, *_ in items]
    existing = [str(p) for p in targets if p.exists()]
    if existing:
        raise InputError(f"would overwrite {existing[0]}; choose an empty folder", path=out)
    check_outputs(targets, [session])
    written = []
    done: list[Path] = []
    try:  # all the files or none: a failure midway (disk full, Ctrl-C) removes those made
        for (name, t, position, force, mode), target in zip(items, targets, strict=True):
            write_atomic(target, trial_csv_text(t, position, force).encode())
            done.append(target)
            written.append({"file": str(target), "name": name, "kind": kind, "mode": mode,
                            "n_samples": int(t.shape[0]), "has_force": force is not None})
    except BaseException:
        for target in done:
            target.unlink(missing_ok=True)
        raise
    if not json_output:
        for row in written:
            console.out(f"{row['file']}: {row['n_samples']} samples ({row['name']})")
    if json_output:
        console.emit_json({"session": str(session), "kind": kind, "files": written})

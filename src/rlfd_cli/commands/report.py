"""``rlfd report``: session report PDFs and JSON, and cohort summaries for many sessions."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rlfd_cli import console
from rlfd_cli.errors import InputError, PartialFailureError
from rlfd_cli.options import bounded


def report(
    sessions: Annotated[
        list[Path],
        typer.Argument(
            help="Session files (.h5) or folders of them.", show_default=False, metavar="SESSION..."
        ),
    ],
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            "-o",
            metavar="DIR",
            help="Folder for the reports (created if needed).",
            show_default=False,
        ),
    ],
    json_only: Annotated[
        bool, typer.Option("--json-only", help="Write only the JSON of every metric, no PDF.")
    ] = False,
    workers: Annotated[
        int,
        bounded(
            "report", "--workers", metavar="N", help="Processes reporting side by side."
        ),
    ] = 2,
    json_output: Annotated[
        bool, typer.Option("--json", help="Print the batch result as JSON.")
    ] = False,
    history: Annotated[
        Path | None,
        typer.Option(
            "--history",
            metavar="DIR",
            help="Folder of the patient's earlier sessions (*.h5): each report compares "
            "with the previous visit and draws the trend. Without it, a single session is "
            "compared with the sessions beside it.",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Write session reports (PDF, JSON) and cohort summaries.

    Per session: a PDF (the safety verdict and outcomes, then assistance, progress over
    visits, reaching measures and the therapist's notes, then Figs 7-10 of the paper) and a
    JSON of every metric (SI units). With several sessions, also cohort.csv and cohort.pdf
    (one row per session). Sessions are opened read-only and never modified. A session that
    cannot be read is listed with its error; the exit code is then 6. A file that does not
    exist stops the command before anything is written (exit 2).
    """
    from rlfd_cli.files.atomic import (
        output_folder,
        refuse_blocked_targets,
        remove_stale_temps,
        write_atomic,
    )
    from rlfd_cli.files.identity import check_outputs, distinct_files
    from rlfd_cli.report.cohort import (
        cohort_csv,
        expand_inputs,
        output_stems,
        run_batch,
        write_cohort_pdf,
    )

    if history is not None and not history.is_dir():
        raise InputError("--history: not a folder of sessions", path=history)
    paths, again = distinct_files(expand_inputs(sessions))
    for path, first in again:  # one report and one cohort row per session file
        same = "given more than once" if path == first else f"the same file as {first}"
        console.warn(f"{path}: {same}; reported once, as {first}")
    if not paths:
        where = ", ".join(str(p) for p in sessions[:3])
        raise InputError(f"no session files found in {where} (folders are searched for *.h5)")
    missing = [p for p in paths if not p.exists()]
    if missing:  # a mistyped name is a usage error (exit 2), not a session that failed
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise InputError(f"session file not found{more}; nothing reported", path=missing[0])
    planned = [out / f"{stem}{ext}" for stem in output_stems(paths)
               for ext in ((".json",) if json_only else (".json", ".pdf"))]
    if len(paths) > 1:
        planned += [out / "cohort.csv", out / "cohort.pdf"]
    check_outputs(planned, paths)  # no output may replace a session (exit 2, nothing written)
    refuse_blocked_targets(planned)  # nor a link, a folder, a device (exit 2, nothing written)
    for output in planned + [out / f"{stem}.pdf" for stem in output_stems(paths)]:
        remove_stale_temps(output)  # left by a killed earlier run (its process is gone)
    output_folder(out, "the output folder")
    console.detail(f"reporting {len(paths)} session(s) into {out}/")
    rows = run_batch(
        paths,
        out,
        json_only=json_only,
        workers=workers,
        progress=lambda items, n: console.progress(items, n, "reporting"),
        history=history,
        with_progress=history is not None or len(paths) == 1,
    )
    cohort = {}
    if len(paths) > 1:
        write_atomic(out / "cohort.csv", cohort_csv(rows))
        cohort["cohort_csv"] = str(out / "cohort.csv")
        if not json_only:
            write_cohort_pdf(rows, out / "cohort.pdf")
            cohort["cohort_pdf"] = str(out / "cohort.pdf")
    failed = [r for r in rows if r["status"] != "ok"]
    if json_output:
        console.emit_json({"sessions": rows, **cohort, "failed": len(failed)})
    else:
        for r in rows:
            if r["status"] == "ok":
                made = r["report_pdf"] or r["report_json"]
                pages = f" ({r['pages']} pages)" if r.get("pages") else ""
                console.out(f"ok      {r['session_file']} -> {made}{pages}")
            else:
                console.out(f"FAILED  {r['session_file']}: {r['error']}")
        for what, where in cohort.items():
            console.out(f"{what.replace('_', ' ')}: {where}")
    if failed:
        raise PartialFailureError(
            f"{len(failed)} of {len(rows)} session(s) could not be reported (listed above)"
        )

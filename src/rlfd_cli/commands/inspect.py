"""``rlfd inspect``: what a session holds, as text, JSON or figures."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rlfd_cli import console
from rlfd_cli.errors import IntegrityError


def inspect(
    session: Annotated[
        Path, typer.Argument(help="Session file (.h5).", show_default=False, metavar="SESSION")
    ],
    json_output: Annotated[
        bool, typer.Option("--json", help="Print one JSON document (keys in docs/json-output.md).")
    ] = False,
    plot: Annotated[
        Path | None,
        typer.Option(
            "--plot", metavar="DIR", help="Write PNG figures into this folder (created if needed)."
        ),
    ] = None,
    verify: Annotated[
        bool, typer.Option("--verify", help="Check every dataset's checksum and the audit chain.")
    ] = False,
) -> None:
    """Summarise what SESSION holds; never modifies it.

    Patient, profile, trials, model (K, BIC), schedule (sigma in m, k in N/m, share of time
    at k_max), assisted runs, audit log and warnings.
    """
    from rlfd_cli.files.identity import check_outputs
    from rlfd_cli.files.session import read_session
    from rlfd_cli.files.verification import verify_session
    from rlfd_cli.workflow.summary import format_summary, session_summary

    if plot is not None and plot.is_dir():  # a figure must never replace the session
        check_outputs(plot.glob("*.png"), [session])
    with read_session(session, structure=not verify) as reader:
        problems = verify_session(reader) if verify else []
        checked = getattr(reader, "datasets_checked", 0)
        if problems and json_output:  # the verdict as data too (the summary may not read)
            console.emit_json({"file": str(session), "verify": {
                "ok": False, "datasets_checked": checked,
                "problems": [p.removeprefix(f"{session}: ") for p in problems]}})
        if len(problems) == 1:  # one problem: it is the error line
            raise IntegrityError("1 integrity problem(s) found: "
                                 f"{problems[0].removeprefix(f'{session}: ')}", path=session)
        if problems:
            for problem in problems:
                console.info(problem)
            raise IntegrityError(f"{len(problems)} integrity problem(s) found", path=session)
        doc = session_summary(reader)
        if verify:
            doc["verify"] = {"ok": True, "datasets_checked": checked, "problems": []}
        figures: list[str] = []
        if plot is not None:
            from rlfd_cli.report.inspect_figures import write_session_figures

            figures = [str(p) for p in write_session_figures(reader, plot)]
            doc["figures"] = figures
    if json_output:
        console.emit_json(doc)
    else:
        console.out(format_summary(doc))
        for figure in figures:
            console.out(f"figure    {figure}")

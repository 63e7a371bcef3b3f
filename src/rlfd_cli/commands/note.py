"""``rlfd note``: add a therapist's note to a session (audited; printed by rlfd report)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rlfd_cli import console


def note(
    session: Annotated[
        Path, typer.Argument(help="Session file (.h5).", show_default=False, metavar="SESSION")
    ],
    text: Annotated[
        str, typer.Argument(help="The note, in quotes (at most 2000 characters).",
                            show_default=False, metavar="TEXT")
    ],
    json_output: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Add a therapist's note to SESSION.

    The note is one audited change (who, when, on which host; part of the audit log's hash
    chain), and rlfd report prints every note, newest first, on its second page (on
    pages after it when they do not fit there). Notes are never edited or
    removed: add another one to correct an earlier one.
    """
    from rlfd_cli.workflow.notes import add_note

    result = add_note(session, text, console.COMMAND_LINE)
    if json_output:
        console.emit_json(result)
        return
    console.out(f"{session}: note added ({result['characters']} characters)")

"""``rlfd key``: the installation's seal key (HMAC-SHA256 seals; docs/session-format.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rlfd_cli import console

KEY_HELP = ("The key file is $RLFD_SEAL_KEY_FILE, else $XDG_CONFIG_HOME/rlfd/seal.key "
            "(default ~/.config/rlfd/seal.key), mode 0600.")


def init(
    json_output: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Create this installation's seal key (32 random bytes, mode 0600).

    From then on every session rlfd writes is sealed with HMAC-SHA256 under the key, and
    every reader refuses (exit 4) a session whose seals were not made with it: one resealed
    with plain sha256 or another key. An existing key is never replaced (exit 2). Keep the
    key file private and backed up: sessions sealed with it cannot be checked without it.
    """
    from rlfd_cli.files.seal_key import create_key

    key = create_key()
    if json_output:
        console.emit_json({"key_file": key.path, "key_id": key.key_id})
        return
    console.out(f"seal key created: {key.path} (id {key.key_id}, mode 0600)")


def show(
    json_output: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Say where this installation's seal key is and its id (never the key itself)."""
    from rlfd_cli.files.seal_key import active_key, key_path

    key = active_key()
    doc = {"key_file": str(key_path()), "key_id": key.key_id if key else None}
    if json_output:
        console.emit_json(doc)
        return
    console.out(f"seal key {doc['key_file']}: " + (f"id {key.key_id}" if key else
                                                     "none (seals are plain sha256)"))


def seal(
    session: Annotated[
        Path, typer.Argument(help="Session file (.h5).", show_default=False, metavar="SESSION")
    ],
    json_output: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Reseal SESSION, sealed with plain sha256, with this installation's key.

    The whole session is checked first, as inspect --verify does (exit 4 and nothing written
    when it does not verify); then every object is resealed with the key in one audited
    commit. Only do this to a session you trust: a plain seal can be rewritten by anyone.
    """
    from rlfd_cli.files.keying import seal_with_key

    result = seal_with_key(session, console.COMMAND_LINE)
    if json_output:
        console.emit_json(result)
        return
    console.out(f"{session}: sealed with key {result['key_id']}")

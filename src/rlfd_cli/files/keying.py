"""``rlfd key seal``: bring a session sealed with plain sha256 under this installation's
key. The whole session is checked first (every plain seal, checksum and rule, as
``inspect --verify`` does), then every object is resealed with the key in one audited
commit. Bless only a session you trust: a plain seal stops accidents, not a person."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py

from rlfd_cli.errors import InputError
from rlfd_cli.files.seal_key import KEYED_PREFIX, active_key, plain_seals
from rlfd_cli.files.sealing import SEAL, plain
from rlfd_cli.files.session_store import SessionWriter


def _root_seal(session: Path) -> str:
    """The root's stored seal, as text (its kind: plain or keyed; empty when the file cannot
    be read: the full check then names why)."""
    try:
        with h5py.File(session, "r", locking=False) as h5:
            return str(plain(h5.attrs.get(SEAL, "")))
    except Exception:
        return ""


def seal_with_key(session: Path, argv: list[str]) -> dict[str, Any]:
    """Reseal ``session`` with the installation's key (refused without one, or when the
    session is already sealed with it); returns what was done."""
    key = active_key()
    if key is None:
        raise InputError("no seal key: create one with rlfd key init first", path=session)
    with SessionWriter(session, argv, must_exist=True) as writer:
        if _root_seal(session).startswith(KEYED_PREFIX):
            raise InputError("is already sealed with a key; nothing was written (rlfd "
                             "inspect --verify checks it)", path=session)
        with plain_seals():
            writer.verify_once(full=True)  # every plain seal, checksum and rule
        with writer.change("key", f"sealed with key {key.key_id}",
                           details={"key_id": key.key_id}, reseal_all=True):
            pass  # the commit reseals every object with the key
    return {"session": str(session), "key_id": key.key_id, "key_file": key.path}

"""Which files a command reads, so that no output ever replaces one of them.

Files are compared by identity (device and inode, after following symbolic links), never by
name: a session passed as ``p.json``, or reached through a link or a hard link, is still the
session. Every reader of a user file calls :func:`register_input`; every output goes through
:func:`refuse_if_input` (``files.atomic`` does it for all of them), and commands that know
their outputs in advance check them all with :func:`check_outputs` before writing anything.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from rlfd_cli.errors import InputError

FileId = tuple[int, int]

#: Identity -> the name the input was given under, for this process (inherited by workers).
_INPUTS: dict[FileId, str] = {}


def file_id(path: str | os.PathLike) -> FileId | None:
    """(device, inode) of the file ``path`` leads to, or None when there is none."""
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return None
    return (st.st_dev, st.st_ino)


def register_input(path: str | os.PathLike) -> None:
    """Remember that this process reads ``path``: no output may replace it."""
    ident = file_id(path)
    if ident is not None:
        _INPUTS.setdefault(ident, str(path))


def registered_inputs() -> dict[FileId, str]:
    return dict(_INPUTS)


def refuse_if_input(output: str | os.PathLike,
                    inputs: Iterable[str | os.PathLike] = ()) -> None:
    """Refuse (exit 2) when ``output`` is the same file as an input of this command."""
    ident = file_id(output)
    if ident is None:
        return
    known = dict(_INPUTS)
    for path in inputs:
        other = file_id(path)
        if other is not None:
            known.setdefault(other, str(path))
    if ident in known:
        raise InputError(f"is the same file as the input {known[ident]}; it would be "
                         "replaced: choose another output folder or name (nothing written)",
                         path=os.fspath(output))


def check_outputs(outputs: Iterable[Path], inputs: Iterable[str | os.PathLike]) -> None:
    """Check every planned output against every input before anything is written."""
    inputs = list(inputs)
    for output in outputs:
        refuse_if_input(output, inputs)


def distinct_files(paths: Iterable[Path]) -> tuple[list[Path], list[tuple[Path, Path]]]:
    """``paths`` with every file given again left out, the first name kept: the same file by
    identity (device and inode: another spelling, ``./s.h5``, a symbolic or hard link), or,
    for a path that leads to no file, by its resolved name. Also the (left out, kept) pairs,
    for a warning."""
    kept: list[Path] = []
    dropped: list[tuple[Path, Path]] = []
    first: dict[object, Path] = {}
    for path in paths:
        key: object = file_id(path) or os.path.realpath(path)
        if key in first:
            dropped.append((path, first[key]))
        else:
            first[key] = path
            kept.append(path)
    return kept, dropped

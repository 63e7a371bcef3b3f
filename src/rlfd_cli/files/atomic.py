"""Writing output files so that nobody ever sees half of one (reports, figures, CSVs).

The content goes to ``.<name>.<pid>.tmp`` in the same folder and is renamed over the target
only when complete; on any error or interruption the temporary file is removed (a Ctrl-C
removes it before it is raised: :func:`rlfd_cli.interrupts.working_copy`).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
from collections.abc import Iterable, Iterator
from pathlib import Path

from rlfd_cli import interrupts
from rlfd_cli.errors import InputError, StorageError
from rlfd_cli.files.identity import refuse_if_input


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path to write; on success rename it to ``path``.

    An output that is the same file as one of the command's inputs is refused (exit 2), before
    and again just before the rename. Copies left by a killed writer of ``path`` (their
    process is gone) are removed first.
    """
    refuse_if_input(path)
    remove_stale_temps(path)
    temp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    # Registered before it exists: a Ctrl-C at any moment removes it (rlfd_cli.interrupts).
    with interrupts.working_copy(temp):
        try:
            yield temp
            refuse_if_input(path)
            os.replace(temp, path)
        except OSError as exc:
            raise StorageError(f"cannot write the file: {exc.strerror or exc}",
                               path=path) from None


def refuse_blocked_targets(targets: Iterable[Path]) -> None:
    """Refuse (exit 2), before anything is written, an output path that exists as anything
    but a regular file: a symbolic link (a dangling one too, which ``exists()`` does not
    see), a folder, a device, a pipe. Writing renames a new file over the path, which would
    replace the link itself, not write where it points. Every writer of output files (export,
    layouts, report) checks its targets here, so the rule is the same for all of them."""
    for target in targets:
        if target.is_symlink() or (target.exists() and not target.is_file()):
            raise InputError("exists and is not a regular file; nothing was written",
                             path=target)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


def remove_stale_temps(path: Path) -> None:
    """Remove ``.<name>.<pid>.tmp`` beside ``path`` whose process no longer runs."""
    pattern = re.compile(re.escape(f".{path.name}.") + r"(\d{1,10})\.tmp")
    try:
        entries = list(os.scandir(path.parent))
    except OSError:
        return
    for entry in entries:
        match = pattern.fullmatch(entry.name)
        if match and int(match[1]) != os.getpid() and not _alive(int(match[1])):
            with contextlib.suppress(OSError):
                if entry.is_file(follow_symlinks=False):
                    os.unlink(entry.path)


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder."""
    with atomic_path(path) as temp:
        temp.write_bytes(data)


def output_folder(folder: Path, what: str = "the folder") -> Path:
    """Create the output folder ``folder`` (and its parents) unless it exists. A path that
    cannot name a folder (a file is in the way, a part is not a folder, too long a name) is
    the user's input (exit 2); a folder the system will not make (permissions, a read-only
    or full disk) is a storage error (exit 5)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        mistake = exc.errno in (errno.EEXIST, errno.ENOTDIR, errno.ENAMETOOLONG)
        error = InputError if mistake else StorageError
        why = ("a file of that name is in the way" if exc.errno == errno.EEXIST
               else exc.strerror or str(exc))
        raise error(f"cannot create {what}: {why}", path=folder) from None
    return folder

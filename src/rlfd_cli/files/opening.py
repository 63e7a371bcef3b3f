"""Opening a session to read it: an rlfd session of a version this rlfd reads, its root
seal right, and (unless the caller lists those problems itself) self-contained and of
plausible size (:mod:`rlfd_cli.files.structure`) before any of it is read."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from rlfd_cli import __version__
from rlfd_cli.errors import InputError, IntegrityError
from rlfd_cli.files.identity import register_input
from rlfd_cli.files.sealing import check_seal
from rlfd_cli.files.spec import FORMAT, FORMAT_VERSION
from rlfd_cli.files.structure import check_structure
from rlfd_cli.files.verified_mark import file_state

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"

def open_for_reading(path: str | Path, *, structure: bool = True) -> h5py.File:
    """Open a session read-only after checking it is an rlfd session this version reads and,
    unless ``structure`` is false (verify lists those problems itself), self-contained and of
    plausible size (:mod:`rlfd_cli.files.structure`)."""
    path = Path(path)
    register_input(path)
    if not path.exists():
        raise InputError("session file not found", path=path)
    if not path.is_file():
        raise InputError("not a regular file (expected a session .h5 file)", path=path)
    try:
        with path.open("rb") as handle:
            signature = handle.read(8)
    except OSError as exc:
        raise InputError(f"cannot read session file: {exc.strerror}", path=path) from None
    if signature != HDF5_SIGNATURE:
        what = "an empty file" if not signature else "not an HDF5 file"
        raise InputError(f"not an rlfd session: {what}", path=path)
    try:
        h5 = h5py.File(path, "r", locking=False)
    except OSError as exc:
        raise IntegrityError(f"damaged HDF5 file (truncated or corrupt): {exc}",
                             path=path) from None
    try:
        check_format(h5, path)
        if structure and file_identity(h5) not in _STRUCTURE_CHECKED:
            check_structure(h5, str(path))  # links, virtual datasets, sizes: before any read
            remember_structure(h5)
    except BaseException:
        h5.close()
        raise
    return h5

#: Identities (:func:`file_identity`) of files this process found self-contained and of
#: plausible size: a command opens its session several times, and the walk over every object
#: costs seconds in a session of a thousand runs. A file changed in any way (even in place)
#: has a new ctime, and a commit makes a new file (a new inode), so neither is taken for one
#: already checked.
_STRUCTURE_CHECKED: set[tuple[int, ...]] = set()

def file_identity(h5: h5py.File) -> tuple[int, ...] | None:
    """(device, inode, size, mtime, ctime) of the file ``h5`` has open (None if unknown)."""
    try:
        state = file_state(h5.id.get_vfd_handle())
    except Exception:
        return None
    return None if state is None else tuple(state)

def remember_structure(h5: h5py.File) -> None:
    identity = file_identity(h5)
    if identity is not None:
        _STRUCTURE_CHECKED.add(identity)

def check_format(h5: h5py.File, path: Path) -> None:
    """Refuse files of another format or of a newer format version."""
    try:
        attrs = dict(h5.attrs)
    except Exception as exc:
        raise IntegrityError(f"damaged HDF5 file: cannot read root attributes ({exc})",
                             path=path) from None
    fmt = attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode("utf-8", "replace")
    if fmt is None:
        raise InputError("not an rlfd session: HDF5 file without a 'format' attribute", path=path)
    if not isinstance(fmt, str):
        raise InputError("not an rlfd session: its 'format' attribute is not text", path=path)
    if fmt != FORMAT:
        raise InputError(f"not an rlfd session: format is {fmt[:40]!r}, expected {FORMAT!r}",
                         path=path)
    version = attrs.get("format_version")
    if not isinstance(version, int | np.integer) or isinstance(version, bool | np.bool_):
        raise InputError("root attribute 'format_version' is missing or not an integer",
                         path=path)
    if int(version) < 1:
        raise InputError(f"not an rlfd session: format_version {int(version)} (rlfd writes "
                         f"1 to {FORMAT_VERSION})", path=path)
    if int(version) > FORMAT_VERSION:
        raise InputError(
            f"format_version {int(version)} was written by a newer rlfd; this rlfd "
            f"{__version__} reads up to {FORMAT_VERSION}: upgrade rlfd", path=path)
    check_seal(h5, str(path))

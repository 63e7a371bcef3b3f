"""Crash-safe, single-writer access to a session's HDF5 file.

How the guarantees are kept:

* **One writer.** A writer holds an exclusive ``flock`` on ``.<name>.lock`` beside the session
  for as long as it runs. A second writer is refused at once (:class:`SessionInUseError`). The
  kernel drops the lock when the process dies, even by SIGKILL, so a lock is never stale.
* **Atomic commits.** Each change is made by HDF5 on an in-memory copy of the session, then
  written with plain writes to ``.<name>.<pid>.tmp``, fsynced and renamed over the session
  (``os.replace``), and the folder is fsynced. A crash at any moment leaves either the old
  file or the new one, never a mix; readers never need the lock; a full disk is a clean error
  (HDF5 never sees it). Leftover copies of a killed writer are removed by the next writer.
* **Verified before written.** The first change of a writer checks the whole file (dataset
  checksums, attribute seals, audit log) and refuses to build on one that does not verify.
* **Audit log.** Every commit appends one JSON entry to ``/audit``; each entry holds the sha256
  of the previous one, and the root records the count and the last entry, so the log can be
  checked to be append-only and complete.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import getpass
import json
import os
import platform
import re
import shutil
import stat
import sys
import uuid
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from rlfd_cli import __version__, interrupts
from rlfd_cli.errors import (
    InputError,
    IntegrityError,
    RlfdError,
    SessionInUseError,
    StorageError,
)
from rlfd_cli.files.attr_schema import AUDIT_ENTRY, check_attrs
from rlfd_cli.files.hdf5_data import STRING, check_seal, printable, seal, text_digest
from rlfd_cli.files.identity import register_input
from rlfd_cli.files.structure import check_structure, structure_problems

FORMAT = "rlfd-session"
#: The newest version this rlfd reads and writes. 3: some trial was made on a layout other
#: than /task's (rlfd_cli.files.session.MULTI_LAYOUT_VERSION; a session becomes version 3
#: when such a trial is recorded); 2: trials named per kind (demo_001, alone_001); 1:
#: trial_001 in both groups (still read, and appended to in its own naming: see
#: rlfd_cli.files.session.trial_stem).
FORMAT_VERSION = 3
#: The version of a new session: 2 until it holds trials on several layouts, so that an rlfd
#: reading up to version 2 still reads every single-layout session.
CREATED_VERSION = 2
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def utc_now() -> str:
    """Current UTC time as ISO 8601 with a Z suffix, to the millisecond."""
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _os_user() -> str:
    try:
        return getpass.getuser()
    except Exception:  # no passwd entry (containers)
        return f"uid:{os.getuid()}"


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
        if structure:
            check_structure(h5, str(path))  # links, virtual datasets, sizes: before any read
    except BaseException:
        h5.close()
        raise
    return h5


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


class SessionWriter:
    """Holds the session's write lock; :meth:`change` commits one atomic change."""

    def __init__(self, path: str | Path, argv: list[str] | None = None, *,
                 must_exist: bool = False) -> None:
        self.given = Path(path)
        self.path = _real_session_path(self.given)
        self.must_exist = must_exist
        self._verified = False
        self.argv = list(sys.argv if argv is None else argv)
        self._lock_path = self.path.with_name(f".{self.path.name}.lock")
        self._lock_fd: int | None = None
        self.commits = 0

    # -- lock -------------------------------------------------------------------------------
    def __enter__(self) -> SessionWriter:
        folder = self.path.parent
        if not folder.is_dir():
            raise InputError("folder does not exist", path=folder)
        if self.must_exist and not self.path.exists():
            raise InputError("session file not found", path=self.given)
        if self.path.exists() and not self.path.stat().st_mode & stat.S_IWUSR:
            raise StorageError("the session file is read-only; nothing was changed (make it "
                               "writable to add to it)", path=self.given)
        try:
            fd = os.open(self._lock_path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        except OSError as exc:
            reason = ("its lock file is a symbolic link" if exc.errno == errno.ELOOP
                      else exc.strerror)
            raise StorageError(f"cannot write in this folder: {reason}",
                               path=folder if exc.errno != errno.ELOOP else self._lock_path
                               ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise SessionInUseError(
                f"session is in use by another rlfd process{holder}; try again when it "
                "has finished", path=self.path) from None
        self._lock_fd = fd
        self._refuse_hard_links()
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
            line = f"pid {os.getpid()}: {' '.join(self.argv)[:200]}\n"
            os.write(fd, line.encode("utf-8", "surrogateescape"))
        self._remove_stale_copies()
        return self

    def _refuse_hard_links(self) -> None:
        """A session with several hard links would be locked once per name, and the first
        commit (a rename) would split it in two: refuse to write to it (exit 2)."""
        try:
            st = os.stat(self.path)
        except OSError:
            return
        links = st.st_nlink
        if stat.S_ISREG(st.st_mode) and links > 1:
            self.__exit__()
            raise InputError(
                f"the session file has {links} hard links (names for the same file); rlfd "
                "cannot lock or update it safely through any of them: make it one file "
                "(cp it to a new name, then use that) and try again; nothing was written",
                path=self.given)

    def __exit__(self, *exc_info: object) -> None:
        if self._lock_fd is not None:
            fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
            os.close(self._lock_fd)
            self._lock_fd = None

    def _remove_stale_copies(self) -> None:
        # Only this session's copies, ".<name>.<pid>.tmp" with <name> taken literally.
        pattern = re.compile(re.escape(f".{self.path.name}.") + r"\d+\.tmp")
        for entry in os.scandir(self.path.parent):
            if pattern.fullmatch(entry.name):
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)

    # -- commits ----------------------------------------------------------------------------
    @property
    def exists(self) -> bool:
        return self.path.exists()

    def verify_once(self) -> None:
        """Check the whole existing file (checksums, seals, audit) before the first change;
        later changes build on commits this writer made itself under the lock."""
        if self._verified:
            return
        from rlfd_cli.files.session import SessionReader

        h5 = open_for_reading(self.path)
        try:  # the same checks as inspect --verify: checksums, seals, audit, every item
            problems = SessionReader(h5, str(self.given)).verify()
        finally:
            h5.close()
        if problems:
            first = problems[0].removeprefix(f"{self.given}: ")
            raise IntegrityError(
                f"does not verify ({first}{'; ...' if len(problems) > 1 else ''}); "
                "nothing was written: run rlfd inspect --verify", path=self.given)
        self._verified = True

    @contextlib.contextmanager
    def change(self, action: str, summary: str | Callable[[], str], *,
               patient_id: str | None = None,
               details: dict[str, Any] | Callable[[], dict[str, Any]] | None = None,
               ) -> Iterator[h5py.File]:
        """Yield a writable copy of the session; on normal exit commit it atomically.

        ``patient_id`` is required when the session does not exist yet (it is created).
        ``summary`` and ``details`` may be functions, called at commit time (when what the
        change did is known).
        On any exception, including KeyboardInterrupt, the copy is discarded and the session
        stays exactly as it was.
        """
        if self._lock_fd is None:
            raise RuntimeError("SessionWriter must be entered before change()")
        temp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        h5: h5py.File | None = None
        try:
            try:
                # HDF5 works on an in-memory copy; only plain Python writes touch the disk, so
                # a full disk is a clean OSError (HDF5 itself misbehaves after a failed write).
                buffer = MemoryFile()
                if self.path.exists():
                    self.verify_once()  # never build on a file that does not verify
                    buffer.load(self.path)
                    h5 = h5py.File(buffer, "r+", locking=False)
                else:
                    if patient_id is None:
                        raise InputError("session does not exist", path=self.path)
                    h5 = h5py.File(buffer, "w-", locking=False)
                    _initialise(h5, patient_id)
                yield h5
                interrupts.check()  # a Ctrl-C Python dropped still stops before the commit
                _append_audit(h5, action, summary() if callable(summary) else summary,
                              self.argv, (details() if callable(details) else details) or {})
                seal_all(h5)
                h5.close()
                h5 = None
                with memoryview(buffer.data) as view:
                    _write_durably(temp, view, like=self.path)
                buffer.data = bytearray()
                os.replace(temp, self.path)
                _fsync_dir(self.path.parent)
                self.commits += 1
            except RlfdError as exc:
                if exc.path is None:  # found in the in-memory copy: name the session file
                    raise type(exc)(str(exc), path=self.given) from None
                raise
            except (OSError, RuntimeError) as exc:
                if not _is_write_failure(exc):
                    raise
                raise _storage_error(exc, self.given) from None
        finally:
            if h5 is not None:
                with contextlib.suppress(Exception):
                    h5.close()
            if temp.exists():
                with contextlib.suppress(OSError):
                    temp.unlink()


class MemoryFile:
    """A growable in-memory file for h5py (its ``fileobj`` driver), holding the session's
    bytes once: the file is read straight into it (``readinto``), grows in place, and is
    written out from it without a copy. (``io.BytesIO`` needs a second copy to load.)"""

    def __init__(self) -> None:
        self.data = bytearray()
        self.pos = 0

    def load(self, path: Path) -> None:
        with path.open("rb") as handle:
            size = os.fstat(handle.fileno()).st_size
            self.data = bytearray(size)
            with memoryview(self.data) as view:
                done = 0
                while done < size:
                    n = handle.readinto(view[done:])
                    if not n:
                        break
                    done += n
            del self.data[done:]
        self.pos = 0

    def readinto(self, target: Any) -> int:
        n = max(0, min(len(target), len(self.data) - self.pos))
        with memoryview(self.data) as view:
            target[:n] = view[self.pos:self.pos + n]
        self.pos += n
        return n

    def read(self, size: int = -1) -> bytes:
        end = len(self.data) if size is None or size < 0 else self.pos + size
        chunk = bytes(self.data[self.pos:end])
        self.pos += len(chunk)
        return chunk

    def write(self, chunk: Any) -> int:
        with memoryview(chunk) as view:
            n = view.nbytes
            if self.pos > len(self.data):
                self.data.extend(bytes(self.pos - len(self.data)))
            self.data[self.pos:self.pos + n] = view.cast("B")
        self.pos += n
        return n

    def seek(self, offset: int, whence: int = 0) -> int:
        base = {0: 0, 1: self.pos, 2: len(self.data)}[whence]
        self.pos = max(0, base + offset)
        return self.pos

    def tell(self) -> int:
        return self.pos

    def truncate(self, size: int | None = None) -> int:
        size = self.pos if size is None else size
        if size < len(self.data):
            del self.data[size:]
        else:
            self.data.extend(bytes(size - len(self.data)))
        return size

    def flush(self) -> None:
        pass

    def readable(self) -> bool:
        return True

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True


def _write_durably(path: Path, data: memoryview, *, like: Path) -> None:
    """Write ``data`` to a new file ``path`` and fsync it; keep ``like``'s permissions."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o644)
    try:
        view = memoryview(data)
        while view:
            written = os.write(fd, view)
            view = view[written:]
        os.fsync(fd)
    finally:
        os.close(fd)
    if like.exists():
        shutil.copymode(like, path)


def _is_write_failure(exc: BaseException) -> bool:
    """An OSError, or one of the RuntimeErrors h5py raises when HDF5 cannot write."""
    if isinstance(exc, OSError):
        return True
    text = str(exc)
    return any(hint in text for hint in ("Unable to", "HDF5", "Can't", "flush", "write"))


def _storage_error(exc: OSError | RuntimeError, path: Path) -> StorageError:
    code = getattr(exc, "errno", None)
    text = str(exc)
    if code in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG) or any(
            hint in text for hint in ("No space", "File too large", "write failed")):
        reason = "disk full (or file size limit reached)"
    elif code in (errno.EACCES, errno.EPERM):
        reason = "permission denied"
    elif code == errno.EROFS:
        reason = "read-only file system"
    else:
        reason = getattr(exc, "strerror", None) or text.splitlines()[0][:200]
    return StorageError(f"cannot write the session: {reason}; the session is unchanged",
                        path=path)


def _read_holder(fd: int) -> str:
    with contextlib.suppress(OSError):
        text = os.pread(fd, 256, 0).decode("utf-8", "replace").strip()
        if text:
            return f" ({text.split(':', 1)[0]})"
    return ""


def _initialise(h5: h5py.File, patient_id: str) -> None:
    h5.attrs["format"] = FORMAT
    h5.attrs["format_version"] = CREATED_VERSION
    h5.attrs["session_id"] = uuid.uuid4().hex
    h5.attrs["patient_id"] = patient_id
    h5.attrs["created_utc"] = utc_now()
    h5.attrs["rlfd_version"] = __version__


def _append_audit(h5: h5py.File, action: str, summary: str, argv: list[str],
                  details: dict[str, Any]) -> None:
    if "audit" not in h5:
        log = h5.create_dataset("audit", shape=(0,), maxshape=(None,), dtype=STRING,
                                chunks=(64,))
        log.attrs["sha256"] = text_digest("")
        previous = ""
    else:
        log = h5["audit"]
        previous = text_digest(_as_text(log[-1])) if log.shape[0] else ""
    entry = {
        "seq": int(log.shape[0]),
        "utc": utc_now(),
        "action": action,
        "summary": summary,
        "argv": argv,
        "rlfd_version": __version__,
        "user": _os_user(),
        "host": platform.node(),
        "pid": os.getpid(),
        "details": details,
        "prev_sha256": previous,
    }
    line = json.dumps(printable(entry), sort_keys=True)  # file names need not be UTF-8
    log.resize((log.shape[0] + 1,))
    log[-1] = line
    log.attrs["sha256"] = text_digest("\n".join(_as_text(x) for x in log[()]))
    h5.attrs["audit_entries"] = int(log.shape[0])  # sealed with the root: the log cannot
    h5.attrs["audit_head_sha256"] = text_digest(line)  # be cut or its last entry swapped


def _as_text(value: Any) -> str:
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def read_audit(h5: h5py.File, file_name: str) -> list[dict[str, Any]]:
    """The audit entries, verified: checksum, hash chain (append-only), and the entry count
    and last entry recorded in the (sealed) root attributes."""
    expected_entries = h5.attrs.get("audit_entries", 0)
    if not isinstance(expected_entries, int | np.integer) or isinstance(
            expected_entries, bool | np.bool_) or not 0 <= expected_entries <= 10**9:
        raise IntegrityError("root attribute 'audit_entries' is not a count", path=file_name)
    expected_entries = int(expected_entries)
    if "audit" not in h5:
        if expected_entries:
            raise IntegrityError(f"/audit is missing ({expected_entries} entries recorded)",
                                 path=file_name)
        return []
    try:
        log = h5["audit"]
        if not isinstance(log, h5py.Dataset) or log.ndim != 1 or log.dtype.kind != "O":
            raise IntegrityError("/audit is not a list of text entries", path=file_name)
        lines = [_as_text(x) for x in log[()]]
        expected = h5["audit"].attrs.get("sha256")
    except Exception as exc:
        raise IntegrityError(f"cannot read /audit: {exc}", path=file_name) from None
    if text_digest("\n".join(lines)) != _as_text(expected):
        raise IntegrityError("checksum mismatch in /audit: audit log is corrupt", path=file_name)
    entries = []
    previous = ""
    for seq, line in enumerate(lines):
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            raise IntegrityError(f"audit entry {seq} is not JSON", path=file_name) from None
        if not isinstance(entry, dict):
            raise IntegrityError(f"audit entry {seq} is not a JSON object", path=file_name)
        check_attrs(entry, AUDIT_ENTRY, f"audit entry {seq}", file_name, tuple(AUDIT_ENTRY))
        if entry.get("seq") != seq or entry.get("prev_sha256") != previous:
            raise IntegrityError(f"audit entry {seq} breaks the hash chain (log was edited)",
                                 path=file_name)
        previous = text_digest(line)
        entries.append(entry)
    if len(lines) != expected_entries or (lines and previous != _as_text(
            h5.attrs.get("audit_head_sha256", ""))):
        raise IntegrityError(f"/audit has {len(lines)} entries but the session recorded "
                             f"{expected_entries} (or its last entry changed)", path=file_name)
    return entries


def seal_all(h5: h5py.File) -> None:
    """Seal the attributes of every object (the root, groups, datasets) before a commit."""
    seal(h5)
    h5.visititems(lambda _, item: seal(item))


def verify_file(h5: h5py.File, file_name: str,
                read_later: Callable[[str], bool] | None = None) -> list[str]:
    """Every problem found: dataset checksums, attribute seals, the audit log. Empty if the
    file verifies. Datasets for which ``read_later(name)`` is true only have their seal
    checked here: the caller reads (and so checksums) them itself."""
    from rlfd_cli.files.hdf5_data import read_array, read_text

    problems: list[str] = structure_problems(h5, file_name)
    if problems:  # reading would follow links or allocate what the file only declares
        return problems

    def visit(name: str, item: Any) -> None:
        try:
            check_seal(item, file_name)
            if isinstance(item, h5py.Dataset) and name != "audit" and not (
                    read_later and read_later(name)):
                base = name.rsplit("/", 1)[-1]
                if item.dtype.kind in "fiub":
                    read_array(item.parent, base, file_name)
                else:
                    read_text(item.parent, base, file_name)
        except IntegrityError as exc:
            problems.append(str(exc))

    try:
        check_seal(h5, file_name)
    except IntegrityError as exc:
        problems.append(str(exc))
    try:
        h5.visititems(visit)
    except Exception as exc:  # damaged object headers or B-trees
        problems.append(f"{file_name}: damaged HDF5 structure: {exc}")
    try:
        read_audit(h5, file_name)
    except IntegrityError as exc:
        problems.append(str(exc))
    except Exception as exc:
        problems.append(f"{file_name}: cannot read /audit: {exc}")
    return problems


def _real_session_path(path: Path) -> Path:
    """Where to write: through a symbolic link to its target (so the link stays a link);
    a dangling link or a loop is refused."""
    if not path.is_symlink():
        return path
    try:
        target = path.resolve(strict=True)
    except (OSError, RuntimeError):
        raise InputError("is a symbolic link that leads nowhere (dangling or a loop)",
                         path=path) from None
    return target


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

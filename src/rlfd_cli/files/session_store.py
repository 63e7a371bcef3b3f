"""Crash-safe, single-writer access to a session's HDF5 file.

How the guarantees are kept:

* **One writer.** A writer holds an exclusive ``flock`` on ``.<name>.lock`` beside the session
  for as long as it runs. A second writer is refused at once (:class:`SessionInUseError`). The
  kernel drops the lock when the process dies, even by SIGKILL, so a lock is never stale.
* **Atomic commits.** Each change is made on a copy: the kernel copies the session to
  ``.<name>.<pid>.tmp`` (``copy_file_range``, so the file never passes through this
  process's memory), HDF5 opens the copy read-write and appends what the change adds, the
  changed objects are resealed, the copy is closed, fsynced and renamed over the session
  (``os.replace``), and the folder is fsynced. A commit writes what it adds plus one kernel
  copy, and its memory does not grow with the session. A crash at any moment leaves either
  the old file or the new one, never a mix (the session itself is never opened for
  writing); readers never need the lock; a full disk fails the write to the copy, which is
  discarded (a clean error, the session unchanged). Leftover copies of a killed writer are
  removed by the next writer.
* **Verified before written.** The first change of a writer checks the whole file (dataset
  checksums, attribute seals, audit log, every item as the commands read it) and refuses to
  build on one that does not verify, unless the lock file's mark
  (:mod:`rlfd_cli.files.verified_mark`) says rlfd checked or committed this very file state;
  then the writer checks what a commit extends (the root, the top-level objects, the audit
  chain) and the command checks what it reads as it reads it. Either way, an object a commit
  reseals is checked in the original first (so damage is never resealed, whatever the mode),
  and what a commit adds is read back with the readers' checks before it is committed, so a
  commit costs what it adds, not what the session holds.
* **Audit log.** Every commit appends one JSON entry to ``/audit``; each entry holds the sha256
  of the previous one, and the root records the count and the last entry, so the log can be
  checked to be append-only and complete.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
import shutil
import stat
import sys
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import h5py

from rlfd_cli import __version__, interrupts
from rlfd_cli.errors import (
    InputError,
    IntegrityError,
    RlfdError,
    SessionInUseError,
    StorageError,
)
from rlfd_cli.files.audit import append_audit, read_audit, utc_now
from rlfd_cli.files.kernel_copy import CopyFile, copy_file, is_write_failure, storage_error
from rlfd_cli.files.opening import open_for_reading, remember_structure
from rlfd_cli.files.sealing import (
    changed_names,
    check_seal,
    members_problem,
    object_addresses,
    seal_changed,
)
from rlfd_cli.files.session import SessionReader
from rlfd_cli.files.spec import CREATED_VERSION, FORMAT, TOP_LEVEL
from rlfd_cli.files.structure import structure_problems
from rlfd_cli.files.validity import added_problems
from rlfd_cli.files.verification import verify_session
from rlfd_cli.files.verified_mark import file_state, make_mark, matches, read_mark, write_lock_text

#: The writable working copy :meth:`SessionWriter.change` yields: what the writers of
#: :mod:`rlfd_cli.files.writer` and the stores take (callers outside files/ never use h5py).
SessionFile = h5py.File

#: The lock descriptors this process holds, with their writers. A forked child (a batch
#: worker) closes its inherited copies at once (:func:`_drop_locks_in_child`): an flock
#: belongs to the open file description, so a child holding a copy would keep the session
#: locked after its parent died. Closing a copy never releases the parent's lock (only
#: LOCK_UN or closing the last copy does), and the child's writer forgets the descriptor so
#: that it never unlocks it. (Descriptors are close-on-exec as well: os.open's default.)
_HELD_LOCKS: dict[int, SessionWriter] = {}

def mount_points(mountinfo: str = "/proc/self/mountinfo") -> set[str]:
    """The mount points this process sees (Linux; empty where there is no mountinfo)."""
    try:
        with open(mountinfo, encoding="utf-8", errors="surrogateescape") as f:
            lines = f.read().splitlines()
    except OSError:
        return set()
    out = set()
    for line in lines:
        fields = line.split(" ")
        if len(fields) > 4:  # field 5: the mount point, with space, tab, newline, \ escaped
            out.add(re.sub(r"\\([0-7]{3})", lambda m: chr(int(m.group(1), 8)), fields[4]))
    return out


def _drop_locks_in_child() -> None:
    for fd, writer in list(_HELD_LOCKS.items()):
        with contextlib.suppress(OSError):
            os.close(fd)
        writer._lock_fd = None
    _HELD_LOCKS.clear()


os.register_at_fork(after_in_child=_drop_locks_in_child)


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
        self._holder = ""
        self._mark: dict | None = None
        #: [dev, ino, size, mtime_ns, ctime_ns] of the file state this writer checked (or
        #: committed): the kernel copy must be of that very state.
        self._checked_state: list[int] | None = None
        self.commits = 0
        #: How the first change checked the existing file: "full" (every item), "marked" (the
        #: lock file's mark matched: what a commit extends), or None (not checked yet).
        self.checked: str | None = None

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
            fd = os.open(self._lock_path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC,
                         0o644)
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
        _HELD_LOCKS[fd] = self
        self._refuse_hard_links()
        self._refuse_mount_point()
        self._mark = read_mark(fd)  # kept: it names the file state last checked in full
        self._holder = f"pid {os.getpid()}: {' '.join(self.argv)[:200]}"
        write_lock_text(fd, self._holder, self._mark)
        self._remove_stale_copies()
        # A mark is only a cache (issue 19): it never stands for the structure, size and
        # link checks of what the command reads. A file changed through a shared memory map
        # keeps its times, and anyone who can write the folder can write the lock file.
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

    def _refuse_mount_point(self) -> None:
        """A session reached as a file bind mount is a second name for another file: the two
        names would be locked apart, and a commit (a rename onto a mount point) fails with
        EBUSY. Refuse it at once (exit 2). A bind-mounted folder is fine: its lock file is
        the same file under both names."""
        if str(self.path.resolve()) in mount_points():
            self.__exit__()
            raise InputError(
                "the session file is a mount point (a bind mount of another file); rlfd "
                "cannot lock or replace it through this name: use the file's own path; "
                "nothing was written", path=self.given)

    def __exit__(self, *exc_info: object) -> None:
        if self._lock_fd is not None:
            _HELD_LOCKS.pop(self._lock_fd, None)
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

    def verify_once(self, *, full: bool = False) -> None:
        """Check the existing file before the first change; later changes build on commits
        this writer made itself under the lock.

        In full (``inspect --verify``'s checks: checksums, seals, audit, every item), unless
        the lock file's mark names this very file state: then only what a commit extends
        without reading it (the root, the seals of the top-level objects, the audit chain).
        """
        if self._verified:
            return
        h5 = open_for_reading(self.path, structure=False)  # verify() checks the structure
        try:
            state = _mark_of(h5, file_state(h5.id.get_vfd_handle()))
            if not full and matches(self._mark, state):
                # links, storage and sizes first (what stops hangs and huge allocations),
                # then what a commit extends
                problems = (structure_problems(h5, str(self.given))
                            or _extended_problems(h5, str(self.given)))
                self.checked = "marked"
            else:  # the same checks as inspect --verify: checksums, seals, audit, every item
                problems = verify_session(SessionReader(h5, str(self.given)))
                self.checked = "full"
                if not problems and state == _mark_of(h5, file_state(
                        h5.id.get_vfd_handle())):  # unchanged while it was read
                    self._set_mark(state)
            if not problems:
                remember_structure(h5)
        finally:
            h5.close()
        if not problems:
            self._checked_state = state["state"] if state else None
        if problems:
            self.checked = None
            first = problems[0].removeprefix(f"{self.given}: ")
            raise IntegrityError(
                f"does not verify ({first}{'; ...' if len(problems) > 1 else ''}); "
                "nothing was written: run rlfd inspect --verify", path=self.given)
        self._verified = True

    def _refuse_changed(self, copied: tuple[list[int] | None, list[int] | None]) -> None:
        """The kernel copy must be of the state this writer checked: the source's fstat
        before and after the copy, and the checked state, all alike (else exit 4, nothing
        written: another program changed the session meanwhile)."""
        before, after = copied
        checked = self._checked_state
        if before is None or after is None or before != after or (
                checked is not None and before != checked):
            raise IntegrityError(
                "the session changed while rlfd was reading it (another program wrote to "
                "it); nothing was written: run the command again", path=self.given)

    def _set_mark(self, mark: dict | None) -> None:
        self._mark = mark
        if self._lock_fd is not None:
            write_lock_text(self._lock_fd, self._holder, mark)

    @contextlib.contextmanager
    def change(self, action: str, summary: str | Callable[[], str], *,
               patient_id: str | None = None,
               details: dict[str, Any] | Callable[[], dict[str, Any]] | None = None,
               reseal_all: bool = False) -> Iterator[h5py.File]:
        """Yield a writable copy of the session; on normal exit commit it atomically.

        ``patient_id`` is required when the session does not exist yet (it is created).
        ``summary`` and ``details`` may be functions, called at commit time (when what the
        change did is known).
        On any exception, including KeyboardInterrupt, the copy is discarded and the session
        stays exactly as it was. ``reseal_all``: reseal every object, not only what the change
        touched (rlfd key seal, after a full check of the plain seals).
        """
        if self._lock_fd is None:
            raise RuntimeError("SessionWriter must be entered before change()")
        temp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        # Registered before the copy exists: a Ctrl-C at any moment removes it (interrupts).
        with interrupts.working_copy(temp):
            h5: h5py.File | None = None
            copy: CopyFile | None = None
            try:
                try:
                    # HDF5 works on a copy of the session made by the kernel (no image of the
                    # file in this process's memory): it appends to the copy in place, so a
                    # commit writes what it adds, plus the copy. The session itself is never
                    # opened for writing; on any error the copy is discarded.
                    original = self.path if self.path.exists() else None
                    if original is not None:
                        self.verify_once()  # never build on a file that does not verify
                        with h5py.File(original, "r", locking=False) as source:
                            before = object_addresses(source)  # the copy's, byte for byte
                        copied = copy_file(self.path, temp)
                        self._refuse_changed(copied)
                        copy = CopyFile(temp)
                        h5 = h5py.File(copy, "r+", locking=False)
                    else:
                        if patient_id is None:
                            raise InputError("session does not exist", path=self.path)
                        copy = CopyFile(temp, create=True)
                        h5 = h5py.File(copy, "w-", locking=False)
                        _initialise(h5, patient_id)
                        before = object_addresses(h5)
                    try:
                        yield h5
                        interrupts.check()  # a Ctrl-C Python dropped still stops the commit
                        append_audit(h5, action, summary() if callable(summary) else summary,
                                      self.argv,
                                      (details() if callable(details) else details) or {})
                        after = object_addresses(h5)  # sealing moves no object
                        if reseal_all:
                            seal_changed(h5)
                        else:
                            seal_changed(h5, before, original, after=after)
                        check_added(h5, changed_names(before, after), str(self.given))
                        audit = (h5.attrs.get("audit_entries"), h5.attrs.get("audit_head_sha256"))
                        h5.close()
                        h5 = None
                    except Exception:
                        copy.raise_write_failure()  # what HDF5 did after it is meaningless
                        raise
                    copy.finish()  # a failed write (full disk) is raised here; else fsync
                    closed = file_state(copy.fd) if copy.fd is not None else None
                    # A Ctrl-C whose raise Python dropped (in a finaliser) has removed the
                    # working copy already: it stops the commit here, as the interrupt.
                    interrupts.check()
                    if self.path.exists():
                        shutil.copymode(self.path, temp)
                    _rename_into_place(temp, self.path, f"{self.given}: {action}")
                    _fsync_dir(self.path.parent)
                    self.commits += 1
                    # This state is the checked one plus what was just read back: mark it (the
                    # copy's descriptor still names the file, renamed: its ctime is the rename's).
                    renamed = file_state(copy.fd) if copy.fd is not None else None
                    # the mark refuses a file that changed between its read-back and now
                    # (dev, inode, size, mtime: a rename changes only the ctime)
                    same = closed is not None and renamed is not None and \
                        closed[:4] == renamed[:4]
                    self._set_mark(make_mark(renamed, *audit) if same else None)
                    self._checked_state = renamed if same else None
                except RlfdError as exc:
                    if exc.path is None:  # found in the working copy: name the session file
                        raise type(exc)(str(exc), path=self.given) from None
                    raise
                except (OSError, RuntimeError) as exc:
                    if not is_write_failure(exc):
                        raise
                    raise storage_error(exc, self.given, self.commits) from None
            finally:
                if h5 is not None:
                    with contextlib.suppress(Exception):
                        h5.close()
                if copy is not None:
                    copy.close()
                if temp.exists():
                    with contextlib.suppress(OSError):
                        temp.unlink()

@interrupts.defer_inside
def _rename_into_place(temp: Path, path: Path, what: str) -> None:
    """The commit (a rename), and its note for an interrupt message, as one step: a Ctrl-C
    here waits until both are done (so "committed" is said exactly when it was). A working
    copy gone because a Ctrl-C removed it (its raise dropped by Python) is that interrupt."""
    try:
        os.replace(temp, path)
    except FileNotFoundError:
        if interrupts.pressed:
            raise KeyboardInterrupt from None
        raise
    interrupts.committed(what)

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

def check_added(h5: h5py.File, names: set[str], file_name: str) -> None:
    """Read back ``names``, what a change created or moved, with the readers' checks (seals,
    checksums, every item it belongs to: :func:`rlfd_cli.files.validity.added_problems`),
    before it is committed: a writer never commits what a reader would refuse. Raises
    IntegrityError (exit 4) naming the first problem."""
    problems = added_problems(SessionReader(h5, file_name), names)
    if problems:
        first = problems[0].removeprefix(f"{file_name}: ")
        raise IntegrityError(f"what this change wrote does not read back ({first}); nothing "
                             "was written (this is a fault in rlfd: please report it)",
                             path=file_name)

def _mark_of(h5: h5py.File, state: list[int] | None) -> dict | None:
    """The mark (:mod:`rlfd_cli.files.verified_mark`) of the file ``h5`` in ``state``."""
    return make_mark(state, h5.attrs.get("audit_entries", 0),
                     h5.attrs.get("audit_head_sha256", ""))

def _extended_problems(h5: h5py.File, file_name: str) -> list[str]:
    """What a commit extends without reading it, checked when the file state is one rlfd
    already checked in full (its root seal is checked on opening): the seal of every
    top-level object (the groups whose counters advance) and the root's and their members,
    and the audit chain."""
    problems: list[str] = []
    try:
        for item in (h5, *(h5[name] for name in h5)):
            raw = check_seal(item, file_name)
            problem = members_problem(item, raw, TOP_LEVEL if item == h5 else ()) \
                if isinstance(item, h5py.Group) else None
            if problem:
                raise IntegrityError(problem, path=file_name)
        read_audit(h5, file_name)
    except IntegrityError as exc:
        problems.append(str(exc))
    except Exception as exc:  # damaged object headers
        if interrupts.caused_by_ctrl_c(exc):
            raise KeyboardInterrupt from None
        problems.append(f"{file_name}: damaged HDF5 structure: {exc}")
    return problems

#: Bytes a session's name leaves for what rlfd keeps beside it, named after it: the lock
#: file ".NAME.lock" and the working copy ".NAME.<pid>.tmp" (a pid has at most 7 digits).
NAME_ROOM = len("..") + 7 + len(".tmp")


def new_session_path(name: str) -> Path:
    """The session file ``rlfd record`` writes, from its argument as typed: a name ending
    in a path separator names a folder and is refused (exit 2; it used to be written as a
    file of that name)."""
    if name.endswith(("/", os.sep)) or (os.altsep and name.endswith(os.altsep)):
        raise InputError("ends in a path separator, so it names a folder: give the "
                         f"session's file name (e.g. {os.path.join(name, 'session.h5')})",
                         path=name)
    return Path(name)


def check_name_length(path: Path) -> None:
    """Refuse (exit 2) a session whose name leaves no room for its lock file and working copy
    within the file system's limit on a name (usually 255 bytes)."""
    size = len(os.fsencode(path.name))
    try:
        limit = os.pathconf(path.parent if path.parent.is_dir() else ".", "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    if size > limit - NAME_ROOM:
        raise InputError(f"the file name is {size} bytes long; a session's may be at most "
                         f"{limit - NAME_ROOM} (rlfd keeps a lock file and a working copy "
                         "beside it, named after it)",
                         path=path.parent / f"{path.name[:24]}…{path.name[-8:]}")


def _real_session_path(path: Path) -> Path:
    """Where to write: through a symbolic link to its target (so the link stays a link);
    a dangling link or a loop is refused, and so is a name too long to write beside."""
    check_name_length(path)
    if not path.is_symlink():
        return path
    try:
        target = path.resolve(strict=True)
    except (OSError, RuntimeError):
        raise InputError("is a symbolic link that leads nowhere (dangling or a loop)",
                         path=path) from None
    check_name_length(target)  # the lock file and working copy are named after the target
    return target

def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

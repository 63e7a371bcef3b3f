"""The working copy a commit writes: made by the kernel (``copy_file_range``), and opened by
HDF5 through :class:`CopyFile`, which reads and writes with ``pread``/``pwrite`` and records
a failed write instead of reporting it to HDF5."""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rlfd_cli import interrupts
from rlfd_cli.errors import StorageError
from rlfd_cli.files.verified_mark import file_state


def copy_file(source: Path, target: Path) -> tuple[list[int] | None, list[int] | None]:
    """Copy ``source`` to a new file ``target`` inside the kernel (``copy_file_range``: a
    reflink where the file system shares blocks, else an in-kernel copy; ``sendfile`` where
    that is unavailable), never through this process's memory. ``target`` is not fsynced
    here: the commit fsyncs it once, after HDF5 has closed it. Returns the source's
    :func:`file_state` before and after the copy (the caller refuses a source that changed)."""
    with source.open("rb") as src:
        before = file_state(src.fileno())
        with contextlib.suppress(FileNotFoundError):
            os.unlink(target)  # a copy of an earlier failed change of this process
        fd = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
        try:
            size = os.fstat(src.fileno()).st_size
            done = 0
            copy: Callable[[int, int, int], int] = _copy_range
            while done < size:
                try:
                    n = copy(src.fileno(), fd, size - done)
                except OSError as exc:
                    if copy is _copy_range and exc.errno in _NO_COPY_RANGE:
                        copy = _send  # e.g. across file systems on old kernels, or FUSE
                        continue
                    raise
                if n == 0:
                    raise OSError(errno.EIO, f"{source} shrank while it was copied")
                done += n
        finally:
            os.close(fd)
        return before, file_state(src.fileno())

_NO_COPY_RANGE = {errno.ENOSYS, errno.EXDEV, errno.EINVAL, errno.EOPNOTSUPP, errno.ENOTSUP}

_COPY_STEP = 1 << 30  # bytes per system call

def _copy_range(src: int, dst: int, left: int) -> int:
    return os.copy_file_range(src, dst, min(left, _COPY_STEP))

def _send(src: int, dst: int, left: int) -> int:
    return os.sendfile(dst, src, None, min(left, _COPY_STEP))

class CopyFile:
    """The working copy as a file object for h5py's ``fileobj`` driver: reads and writes go
    straight to the file with ``pread``/``pwrite`` (nothing is held in memory), and a write
    that fails (a full disk, a file size limit) is recorded instead of reported to HDF5,
    which misbehaves after a failed write (it can crash at exit). The copy is discarded in
    that case: :meth:`finish` or :meth:`raise_write_failure` raises the recorded error."""

    def __init__(self, path: Path, *, create: bool = False) -> None:
        flags = os.O_RDWR | os.O_NOFOLLOW | (os.O_CREAT | os.O_EXCL if create else 0)
        self.fd: int | None = os.open(path, flags, 0o644)
        self.pos = 0
        self.size = os.fstat(self.fd).st_size
        self.failure: OSError | None = None

    def _fd(self) -> int:
        if self.fd is None:
            raise ValueError("the working copy is closed")
        return self.fd

    def readinto(self, target: Any) -> int:
        with memoryview(target) as view:
            n = os.preadv(self._fd(), [view.cast("B")], self.pos)
        self.pos += n
        return n

    def read(self, size: int = -1) -> bytes:
        size = max(0, self.size - self.pos) if size is None or size < 0 else size
        data = os.pread(self._fd(), size, self.pos)
        self.pos += len(data)
        return data

    def write(self, chunk: Any) -> int:
        with memoryview(chunk) as view:
            data = view.cast("B")
            n = data.nbytes
            if self.failure is None:
                try:
                    done = 0
                    while done < n:
                        done += os.pwrite(self._fd(), data[done:], self.pos + done)
                except OSError as exc:
                    self.failure = exc
        self.pos += n
        self.size = max(self.size, self.pos)
        return n

    def seek(self, offset: int, whence: int = 0) -> int:
        base = {0: 0, 1: self.pos, 2: self.size}[whence]
        self.pos = max(0, base + offset)
        return self.pos

    def tell(self) -> int:
        return self.pos

    def truncate(self, size: int | None = None) -> int:
        size = self.pos if size is None else size
        if self.failure is None:
            try:
                os.ftruncate(self._fd(), size)
            except OSError as exc:
                self.failure = exc
        self.size = size
        return size

    def flush(self) -> None:
        pass

    def readable(self) -> bool:
        return True

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def raise_write_failure(self) -> None:
        if self.failure is not None:
            raise self.failure

    def finish(self) -> None:
        """Raise the first failed write, else make the copy durable (fsync)."""
        self.raise_write_failure()
        os.fsync(self._fd())

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


for _method in ("readinto", "read", "write", "seek", "tell", "truncate", "flush"):
    interrupts.defer_inside(getattr(CopyFile, _method))  # HDF5's C code calls these


def is_write_failure(exc: BaseException) -> bool:
    """An OSError, or one of the RuntimeErrors h5py raises when HDF5 cannot write."""
    if isinstance(exc, OSError):
        return True
    text = str(exc)
    return any(hint in text for hint in ("Unable to", "HDF5", "Can't", "flush", "write"))

def storage_error(exc: OSError | RuntimeError, path: Path, earlier: int = 0) -> StorageError:
    """The one-line error of a change that could not be written; ``earlier``: the changes
    the same writer (one command) committed before it, which are kept."""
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
    kept = ("the session is unchanged" if not earlier else
            f"this change was not written; the command's {earlier} earlier "
            f"{'change is' if earlier == 1 else 'changes are'} kept")
    return StorageError(f"cannot write the session: {reason}; {kept}", path=path)

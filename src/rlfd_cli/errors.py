"""Error types and the exit codes they map to (the one table of exit codes).

Every error a user can cause is an :class:`RlfdError`; the CLI prints its message on one
line to stderr and exits with its code. Anything else is a bug (exit 1).
"""

from __future__ import annotations

from enum import IntEnum
from pathlib import Path


class ExitCode(IntEnum):
    """Documented process exit codes (README, "Exit codes")."""

    OK = 0
    INTERNAL = 1  # a bug in rlfd: please report it (run with --debug for the traceback)
    INVALID_INPUT = 2  # bad file contents, bad option, missing file, wrong format
    SESSION_IN_USE = 3  # another rlfd process is writing the session
    INTEGRITY = 4  # a checksum or the audit chain does not verify; file corrupt
    IO_FAILURE = 5  # cannot write: permission denied, disk full, read-only file system
    PARTIAL_FAILURE = 6  # a batch finished but some items failed (listed in the output)
    RUN_STOPPED = 7  # a run ended with a protective stop or without a valid final position
    CHECK_FAILED = 8  # rlfd check failed, or the safety gate refused a run (no passing check)
    RUN_COLLIDED = 9  # rlfd assist: a run touched a wall (runs stored; 7 wins when both)
    HUNG_UP = 129  # SIGHUP (the terminal closed): stopped as for Ctrl-C
    INTERRUPTED = 130  # Ctrl-C (SIGINT): stopped cleanly, nothing half-written
    TERMINATED = 143  # SIGTERM (kill, a batch runner, a service manager): as for Ctrl-C


class RlfdError(Exception):
    """An error the user can act on. ``str(error)`` is the one-line message."""

    exit_code: ExitCode = ExitCode.INTERNAL

    def __init__(
        self, message: str, *, path: str | Path | None = None, line: int | None = None
    ) -> None:
        self.path = None if path is None else str(path)
        self.message = message  # without the path
        where = self.path if line is None or self.path is None else f"{self.path}:{line}"
        super().__init__(f"{where}: {message}" if where else message)


class InputError(RlfdError):
    """Invalid input: a file's contents, an option's value, a missing file."""

    exit_code = ExitCode.INVALID_INPUT


class SessionInUseError(RlfdError):
    """Another process holds the session's write lock."""

    exit_code = ExitCode.SESSION_IN_USE


class IntegrityError(RlfdError):
    """Stored data does not match its checksum, or the file structure is damaged."""

    exit_code = ExitCode.INTEGRITY


class StorageError(RlfdError):
    """The operating system refused a write (permissions, disk full, read-only)."""

    exit_code = ExitCode.IO_FAILURE


class OutputError(StorageError):
    """stdout would not take the command's output (a full disk, a closed device): exit 5.
    Raised by :mod:`rlfd_cli.console`; :func:`rlfd_cli.cli.run` adds what was committed."""

    def __init__(self, exc: OSError) -> None:
        self.cause = exc
        super().__init__(f"cannot write the output to stdout: {output_reason(exc)}")


def output_reason(exc: OSError) -> str:
    """Why stdout refused a write, in the words of the exit code table."""
    import errno

    if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
        return "disk full (or file size limit reached)"
    return exc.strerror or str(exc) or type(exc).__name__


class PartialFailureError(RlfdError):
    """A batch ran to the end but some of its items failed."""

    exit_code = ExitCode.PARTIAL_FAILURE


class RunStoppedError(RlfdError):
    """Runs were made and stored, but one ended with a protective stop or without a valid
    final position (the robot's state is not what a clean run leaves)."""

    exit_code = ExitCode.RUN_STOPPED


class RunCollidedError(RlfdError):
    """Runs were made and stored, and one touched a wall (a protective stop, exit 7, wins)."""

    exit_code = ExitCode.RUN_COLLIDED


class CheckFailedError(RlfdError):
    """``rlfd check`` ran to the end and the model failed it (collisions above the limit)."""

    exit_code = ExitCode.CHECK_FAILED


def find_cause(exc: BaseException, kind: type[BaseException] | tuple[type[BaseException], ...],
               *, before: BaseException | None = None) -> BaseException | None:
    """``exc`` itself or the first exception of ``kind`` it was raised from or while
    handling (its ``__cause__`` / ``__context__`` chain), or None. ``before``: the exception
    being handled when the operation that raised ``exc`` began (``sys.exception()``); the
    chain stops there, so a failure the caller was already handling is not taken for one of
    the operation's own."""
    seen: set[int] = set()
    link: BaseException | None = exc
    while link is not None and id(link) not in seen and link is not before:
        if isinstance(link, kind):
            return link
        seen.add(id(link))
        link = link.__cause__ or link.__context__
    return None

"""Where output goes: data to stdout, diagnostics and progress to stderr.

Kept free of heavy imports; rich is imported only when a progress bar is shown.
"""

from __future__ import annotations

import contextlib
import json
import math
import shlex
import sys
from collections.abc import Iterable, Iterator
from typing import Any, TypeVar

T = TypeVar("T")

#: The command line of this invocation (set by :func:`rlfd_cli.cli.run`), for audit logs.
COMMAND_LINE: list[str] = ["rlfd"]

QUIET, NORMAL, VERBOSE = 0, 1, 2
#: How much goes to stderr: set by -q/--quiet and -v/--verbose (see rlfd_cli.cli). Errors
#: and warnings are always shown, and data on stdout never depends on it.
VERBOSITY = NORMAL


def set_verbosity(level: int) -> None:
    global VERBOSITY
    VERBOSITY = level


def _jsonable(value: Any) -> Any:
    """Convert numpy scalars/arrays and non-finite floats to plain JSON values."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist"):  # numpy scalar or array
        return _jsonable(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def to_json(document: Any) -> str:
    """The JSON text rlfd prints for ``--json`` (strict JSON: no NaN, numpy converted)."""
    return json.dumps(_jsonable(document), indent=2, allow_nan=False)


def emit_json(document: Any) -> None:
    """Print one JSON document to stdout."""
    _write_out(to_json(document) + "\n")


@contextlib.contextmanager
def _stdout_checked() -> Iterator[None]:
    """A write to stdout: a broken pipe passes as it is (the reader went away; the CLI stops
    quietly); any other refusal (a full disk, ``> /dev/full``) becomes an
    :class:`~rlfd_cli.errors.OutputError` (exit 5)."""
    try:
        yield
    except BrokenPipeError:
        raise
    except OSError as exc:
        from rlfd_cli.errors import OutputError

        raise OutputError(exc) from None


def _write_out(text: str) -> None:
    with _stdout_checked():
        sys.stdout.write(text)


def flush_out() -> None:
    """Flush stdout. The CLI does it before it exits, so that output the buffer held back
    and the system refuses fails as the command's error (exit 5), not unseen at exit."""
    with _stdout_checked():
        sys.stdout.flush()


def shell_word(value: Any) -> str:
    """``value`` (a path) as one word of a command a user can paste into a shell: quoted
    when it holds spaces or other shell characters ("Sitzung Müller.h5")."""
    return shlex.quote(str(value))


def range_text(low: float, high: float, unit: str, digits: int = 0) -> str:
    """``low .. high unit`` as printed (e.g. "300 .. 1800 N/m"), or one value when both
    print the same ("1800 N/m throughout": a stiffness at k_max all along is no range)."""
    a, b = f"{low:.{digits}f}", f"{high:.{digits}f}"
    return f"{a} {unit} throughout" if a == b else f"{a} .. {b} {unit}"


def out(text: str = "") -> None:
    """Print data (summaries, tables) to stdout."""
    _write_out(text + "\n")


def info(text: str) -> None:
    """Print a diagnostic line to stderr (always: problems the user must see)."""
    sys.stderr.write(text + "\n")


def note(text: str) -> None:
    """Print a progress or guidance line to stderr (not with --quiet)."""
    if VERBOSITY >= NORMAL:
        sys.stderr.write(text + "\n")
        sys.stderr.flush()


def detail(text: str) -> None:
    """Print a line to stderr only with --verbose."""
    if VERBOSITY >= VERBOSE:
        sys.stderr.write(text + "\n")
        sys.stderr.flush()


def warn(text: str) -> None:
    """Print a warning line to stderr."""
    sys.stderr.write(f"warning: {text}\n")


#: A step shows a progress bar only once it has taken this long (s): short steps stay silent.
PROGRESS_DELAY_S = 2.0


def progress(items: Iterable[T], total: int, description: str) -> Iterator[T]:
    """Yield ``items``; on a terminal (stderr) and without --quiet, a step still running
    after PROGRESS_DELAY_S shows a bar with the items done, the time taken and an estimate
    of the time left (from the items done so far). Nothing is drawn elsewhere: pipes, files
    and --quiet get no progress output at all."""
    if not sys.stderr.isatty() or VERBOSITY < NORMAL:
        yield from items
        return
    import threading

    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), TextColumn("left"), TimeRemainingColumn(),
                   transient=True, console=Console(stderr=True))
    task = bar.add_task(description, total=total)
    timer = threading.Timer(PROGRESS_DELAY_S, bar.start)
    timer.daemon = True
    timer.start()
    try:
        for item in items:
            yield item
            bar.advance(task)
    finally:
        timer.cancel()
        bar.stop()

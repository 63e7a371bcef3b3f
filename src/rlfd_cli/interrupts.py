"""Ctrl-C that stops a command cleanly, never inside HDF5.

SIGTERM (a batch runner, ``kill``, a service manager) and SIGHUP (the terminal closed) stop a
command the same way as Ctrl-C (SIGINT): everything below holds for each of the three, and
:func:`stop_signal` says which one arrived (the exit code is 128 + its number). A SIGTERM or
SIGHUP that rlfd was started ignoring (``nohup rlfd ...``) stays ignored.

* A KeyboardInterrupt raised while a weakref callback or finalizer runs cannot propagate:
  Python prints "Exception ignored ..." and goes on. The handler also sets a flag, writers
  call :func:`check` before every commit so such a Ctrl-C still stops the command cleanly,
  and the note Python would print is left out (the flag carries the interrupt).
* A KeyboardInterrupt raised while h5py runs (its Python layer, or a file-object callback
  that HDF5's C code called) leaves h5py's locks and object handles in a state it reports as
  ``SystemError`` or damage, and tracebacks from object finalizers. So when Ctrl-C arrives
  with h5py or a registered callback (:func:`defer_inside`) on the stack, it is remembered
  and raised a moment later, once the stack is back in rlfd's own code (a 5 ms timer,
  SIGALRM, checks again). A second check at every commit (:func:`check`) stays.
* **Working copies never outlive a Ctrl-C, by construction.** A writer registers its working
  copy (:func:`working_copy`) *before* the copy exists; every place where rlfd raises the
  KeyboardInterrupt of a Ctrl-C first removes the registered copies. So whatever the moment
  (inside the writer's own clean-up too, where a raise would skip the rest of a ``finally``),
  the exception that ends the command is only raised once no working copy is left. A copy
  already renamed over its target is gone from its temporary name: removing it is a no-op.
* **What was committed.** A writer reports each commit (:func:`committed`) right after its
  rename, so the interrupt message says which changes were kept (:func:`kept_note`).
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import signal
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from types import CodeType, FrameType
from typing import Any

pressed = False
#: The stop signals handled as Ctrl-C, and the one that arrived first (:func:`stop_signal`).
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, name))
_received: int = signal.SIGINT
#: The handlers of SIGTERM and SIGHUP before :func:`install`, given back by :func:`finish`.
_previous: dict[int, Any] = {}
#: Set by :func:`finish` once the command is over: a later Ctrl-C raises nothing.
_finished = False
RETRY_S = 0.005
#: Working copies (temporary files) of writers now running: removed before any Ctrl-C is
#: raised (module docstring).
_WORKING_COPIES: set[str] = set()
#: Changes committed by this process, in order ("<file>: <action>").
_COMMITTED: list[str] = []


@contextlib.contextmanager
def working_copy(path: Path) -> Iterator[Path]:
    """Register ``path`` as a working copy for the block (enter *before* creating it); on
    leaving, by any way, the copy is removed if it still exists (i.e. was not renamed)."""
    key = os.fspath(path)
    _WORKING_COPIES.add(key)
    try:
        yield path
    finally:
        with contextlib.suppress(OSError):
            os.unlink(key)
        _WORKING_COPIES.discard(key)


def _remove_working_copies() -> None:
    for key in list(_WORKING_COPIES):
        with contextlib.suppress(OSError):
            os.unlink(key)


def _raise() -> None:
    """Raise the Ctrl-C, once no working copy is left; the retry timer is cancelled first, so
    one Ctrl-C is raised once (a timer left armed would raise it again after the command had
    already stopped for it)."""
    signal.setitimer(signal.ITIMER_REAL, 0)
    _remove_working_copies()
    raise KeyboardInterrupt


def committed(what: str) -> None:
    """Record that a change was committed (renamed into place), e.g. "s.h5: fit"."""
    _COMMITTED.append(what)


def committed_changes() -> list[str]:
    """The changes this command committed so far, in order (see :func:`committed`)."""
    return list(_COMMITTED)


def kept_note() -> str:
    """What an interrupted command kept: the changes committed before the Ctrl-C."""
    if not _COMMITTED:
        return "everything committed before is kept"
    last = _COMMITTED[-1]
    more = f" ({len(_COMMITTED)} commits)" if len(_COMMITTED) > 1 else ""
    return f"committed before the interrupt and kept: {last}{more}"


def _package_dir(name: str) -> str:
    """The folder of package ``name`` with a trailing separator, found without importing it
    (h5py is not loaded at start-up); "\0" (matches no file) when it is not installed."""
    spec = importlib.util.find_spec(name)
    locations = spec.submodule_search_locations if spec else None
    return os.path.join(next(iter(locations)), "") if locations else "\0"


_H5PY = _package_dir("h5py")
_RLFD = os.path.join(os.path.dirname(os.path.abspath(__file__)), "")
_DEFERRED: set[CodeType] = set()


def defer_inside(function: Callable[..., Any]) -> Callable[..., Any]:
    """Mark ``function`` (e.g. a file-object method HDF5 calls back) as a place where Ctrl-C
    must not raise; returns it (usable as a decorator)."""
    _DEFERRED.add(function.__code__)
    return function


def unsafe(frame: FrameType | None) -> bool:
    """Whether Ctrl-C must not raise at ``frame``: h5py's Python layer is met going outwards
    before the first frame of rlfd's own code, or a :func:`defer_inside` function is anywhere
    on the stack (a helper it calls, e.g. the working copy's descriptor lookup inside HDF5's
    write callback, must not raise either: the exception would be dropped by HDF5 and the
    write lost). (rlfd code that h5py calls back, e.g. a ``visititems`` walk over a whole
    session, stays interruptible: h5py passes its exceptions on.)"""
    in_rlfd = False
    while frame is not None:
        code = frame.f_code
        if code in _DEFERRED:
            return True
        if not in_rlfd:
            if code.co_filename.startswith(_H5PY):
                return True
            in_rlfd = code.co_filename.startswith(_RLFD)
        frame = frame.f_back
    return False


def _on_stop_signal(signum: int, frame: FrameType | None) -> None:
    global pressed, _received
    if _finished:
        return
    if not pressed:
        _received = signum
    pressed = True
    if unsafe(frame):
        signal.setitimer(signal.ITIMER_REAL, RETRY_S)  # _on_retry raises it outside h5py
        return
    _raise()


def _on_retry(signum: int, frame: FrameType | None) -> None:
    if _finished or not pressed:
        return
    if unsafe(frame):
        signal.setitimer(signal.ITIMER_REAL, RETRY_S)
        return
    _raise()


def _unraisable(info: Any) -> None:
    if isinstance(info.exc_value, KeyboardInterrupt):
        return  # remembered in `pressed`; check() raises it again before the next commit
    sys.__unraisablehook__(info)


def install() -> None:
    global _finished, _received
    _finished = False
    _received = signal.SIGINT
    _COMMITTED.clear()  # one command's changes (tests run many commands in one process)
    for signum in STOP_SIGNALS:
        if signum != signal.SIGINT and signal.getsignal(signum) is signal.SIG_IGN:
            continue  # ignored by whoever started rlfd (nohup, a supervisor): left so
        old = signal.signal(signum, _on_stop_signal)
        if signum != signal.SIGINT and old is not _on_stop_signal:
            _previous[signum] = old
    signal.signal(signal.SIGALRM, _on_retry)
    sys.unraisablehook = _unraisable


def finish() -> None:
    """The command is over (finished or stopped): a later Ctrl-C is ignored and the retry
    timer cancelled, so nothing raises while the exit code and messages go out. The flag is
    set first: from then on neither handler raises, whatever is still pending."""
    global _finished
    _finished = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.setitimer(signal.ITIMER_REAL, 0)
    for stream in (sys.stdout, sys.stderr):  # the output is out before a signal can end
        with contextlib.suppress(OSError, ValueError, AttributeError):  # the process
            stream.flush()
    # SIGTERM and SIGHUP get their earlier handlers back (the default ends the process):
    # a command that is over has nothing left to keep whole, and ignoring them would leave
    # an exiting process unkillable but by SIGKILL (or a test runner that calls rlfd
    # in-process deaf to them).
    for signum, old in _previous.items():
        signal.signal(signum, old if old is not None else signal.SIG_DFL)
    _previous.clear()


@contextlib.contextmanager
def stop_signals_blocked() -> Iterator[None]:
    """Block the stop signals (SIGINT, SIGTERM, SIGHUP) in the calling thread for the block:
    a worker forked inside it starts with them blocked, so a signal sent to the whole
    process group (Ctrl-C in a terminal, a closed terminal, ``kill -TERM -PGID``) cannot
    reach it before :func:`ignore_stop_signals` runs there. (This process still gets them:
    through another thread, or once the block ends.)"""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def worker_pool(workers: int) -> Iterator[Any]:
    """A fork ``multiprocessing.Pool`` of ``workers`` whose workers ignore Ctrl-C and SIGHUP
    and die at SIGTERM: a signal to the process group reaches them too, and a
    KeyboardInterrupt in a worker would leave the parent waiting for its result for ever.
    Closed and joined after the block; terminated when the block raises (a stop or an
    error: its work is thrown away)."""
    import functools
    import multiprocessing

    with stop_signals_blocked():
        pool = multiprocessing.get_context("fork").Pool(
            workers, initializer=functools.partial(ignore_stop_signals, keep_sigterm=True))
    try:
        yield pool
    except BaseException:
        pool.terminate()
        pool.join()
        raise
    pool.close()
    pool.join()


def ignore_stop_signals(keep_sigterm: bool = False) -> None:
    """First thing in a worker process forked inside :func:`stop_signals_blocked`: ignore
    the stop signals, then unblock them (one that came in between is dropped). The parent
    decides when its workers stop; they end with it. ``keep_sigterm``: SIGTERM keeps its
    default action (it ends the worker), for a ``multiprocessing.Pool``, whose
    ``terminate()`` ends its workers with SIGTERM."""
    for signum in STOP_SIGNALS:
        keep = keep_sigterm and signum == signal.SIGTERM
        signal.signal(signum, signal.SIG_DFL if keep else signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


def stop_signal() -> int:
    """The stop signal that ended the command (SIGINT when none did, e.g. typer's Abort)."""
    return _received


def stopped_by() -> str:
    """How the stop is named in its message: "interrupted" (Ctrl-C), "terminated (SIGTERM)"
    or "hung up (SIGHUP: the terminal closed)"."""
    if _received == getattr(signal, "SIGTERM", None):
        return "terminated (SIGTERM)"
    if _received == getattr(signal, "SIGHUP", None):
        return "hung up (SIGHUP: the terminal closed)"
    return "interrupted"


def check() -> None:
    if pressed:
        _raise()


def caused_by_ctrl_c(exc: BaseException) -> bool:
    """Whether ``exc`` is how a Ctrl-C surfaced: a KeyboardInterrupt raised inside a C
    extension's callback (h5py's lock, a finaliser) comes out as another exception, e.g.
    ``SystemError: ... returned a result with an exception set``, chained to it."""
    from rlfd_cli.errors import find_cause

    if find_cause(exc, KeyboardInterrupt) is not None:
        return True
    return pressed and isinstance(exc, SystemError)

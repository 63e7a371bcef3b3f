"""Ctrl-C that stops a command cleanly, never inside HDF5.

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
"""

from __future__ import annotations

import importlib.util
import os
import signal
import sys
from collections.abc import Callable
from types import CodeType, FrameType
from typing import Any

pressed = False
RETRY_S = 0.005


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
    """Whether Ctrl-C must not raise at ``frame``: going outwards to the first frame of rlfd's
    own code, that frame is a :func:`defer_inside` function, or h5py's Python layer was met
    on the way there. (rlfd code that h5py calls back, e.g. a ``visititems`` walk over a whole
    session, stays interruptible: h5py passes its exceptions on.)"""
    while frame is not None:
        code = frame.f_code
        if code in _DEFERRED or code.co_filename.startswith(_H5PY):
            return True
        if code.co_filename.startswith(_RLFD):
            return False
        frame = frame.f_back
    return False


def _on_sigint(signum: int, frame: FrameType | None) -> None:
    global pressed
    pressed = True
    if unsafe(frame):
        signal.setitimer(signal.ITIMER_REAL, RETRY_S)  # _on_retry raises it outside h5py
        return
    raise KeyboardInterrupt


def _on_retry(signum: int, frame: FrameType | None) -> None:
    if not pressed:
        return
    if unsafe(frame):
        signal.setitimer(signal.ITIMER_REAL, RETRY_S)
        return
    raise KeyboardInterrupt


def _unraisable(info: Any) -> None:
    if isinstance(info.exc_value, KeyboardInterrupt):
        return  # remembered in `pressed`; check() raises it again before the next commit
    sys.__unraisablehook__(info)


def install() -> None:
    signal.signal(signal.SIGINT, _on_sigint)
    signal.signal(signal.SIGALRM, _on_retry)
    sys.unraisablehook = _unraisable


def check() -> None:
    if pressed:
        raise KeyboardInterrupt


def caused_by_ctrl_c(exc: BaseException) -> bool:
    """Whether ``exc`` is how a Ctrl-C surfaced: a KeyboardInterrupt raised inside a C
    extension's callback (h5py's lock, a finaliser) comes out as another exception, e.g.
    ``SystemError: ... returned a result with an exception set``, chained to it."""
    from rlfd_cli.errors import find_cause

    if find_cause(exc, KeyboardInterrupt) is not None:
        return True
    return pressed and isinstance(exc, SystemError)

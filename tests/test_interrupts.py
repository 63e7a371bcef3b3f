"""Ctrl-C never raises inside h5py or a callback HDF5 makes into rlfd: it is remembered and
raised once the stack is back in rlfd's own code (rlfd_cli.interrupts). The Ctrl-C suite in
test_crash_safety.py hit both failure modes at random moments (a SystemError from h5py's
lock, tracebacks from object finalizers writing through the working copy)."""

from __future__ import annotations

import os
import signal
import sys
import time

import h5py
import numpy as np
import pytest

from rlfd_cli import interrupts


@pytest.fixture
def handlers():
    """rlfd's handlers installed for the test, the previous ones restored after it."""
    old = {s: signal.getsignal(s) for s in (*interrupts.STOP_SIGNALS, signal.SIGALRM)}
    old_hook = sys.unraisablehook
    interrupts.install()
    interrupts.pressed = False
    yield
    signal.setitimer(signal.ITIMER_REAL, 0)
    for s, handler in old.items():
        signal.signal(s, handler)
    interrupts._previous.clear()
    sys.unraisablehook = old_hook
    interrupts.pressed = False


def _spin(seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


#: Set by the callback as its last act: a Ctrl-C raised inside it would leave this empty.
REACHED_THE_END: list[bool] = []


@interrupts.defer_inside
def _callback_hdf5_would_make() -> str:
    os.kill(os.getpid(), signal.SIGINT)
    _spin(0.05)  # the handler runs here, inside the callback: it must not raise
    REACHED_THE_END.append(True)  # still inside: the deferral covers this line and the return
    return "returned"


def test_ctrl_c_inside_a_registered_callback_is_raised_after_it_returns(handlers) -> None:
    """The retry timer (5 ms) may raise as soon as the callback has returned, so everything
    after the call is inside pytest.raises (a Ctrl-C escaping the test would stop the run)."""
    REACHED_THE_END.clear()
    started = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        _callback_hdf5_would_make()
        _spin(2.0)  # rlfd's own code: the retry timer raises it here at the latest
    assert REACHED_THE_END == [True]  # not raised inside the callback
    assert interrupts.pressed
    assert time.monotonic() - started < 1.0


def test_ctrl_c_in_rlfds_own_code_raises_at_once(handlers) -> None:
    assert not interrupts.unsafe(sys._getframe())
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGINT)
        _spin(1.0)


def test_h5pys_own_frames_count_as_inside_h5py(tmp_path) -> None:
    """A callback h5py calls (visititems) runs with h5py's Python layer on the stack; a plain
    function does not."""
    path = tmp_path / "f.h5"
    with h5py.File(path, "w") as h5:
        h5["x"] = np.arange(3)
    seen = []
    with h5py.File(path, "r") as h5:
        h5.visititems(lambda name, item: seen.append(interrupts.unsafe(sys._getframe())))
    assert seen == [True]
    assert not interrupts.unsafe(sys._getframe())


def _raised_within(seconds: float) -> bool:
    """Whether a KeyboardInterrupt arrives while spinning in rlfd-free code for ``seconds``."""
    try:
        _spin(seconds)
    except KeyboardInterrupt:
        return True
    return False


def test_one_ctrl_c_is_raised_once(handlers) -> None:
    """A Ctrl-C deferred inside a callback arms the retry timer; when a writer's check raises
    it first, the timer must not raise it a second time later (CI met that second raise
    while the command was already exiting with "interrupted", a traceback after the
    message)."""
    with pytest.raises(KeyboardInterrupt):
        _callback_hdf5_would_make()  # arms the 5 ms retry timer
        interrupts.check()  # the commit's check raises it first
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    assert not _raised_within(0.1)


def test_after_finish_no_ctrl_c_raises(handlers) -> None:
    """Once the command is over, neither a pending press (its retry timer armed) nor a new
    Ctrl-C raises; install() arms the handling again for the next command."""
    interrupts.pressed = True
    signal.setitimer(signal.ITIMER_REAL, interrupts.RETRY_S)
    interrupts.finish()
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    os.kill(os.getpid(), signal.SIGINT)
    assert not _raised_within(0.05)
    interrupts._on_retry(signal.SIGALRM, None)  # a timer already due when finish() ran
    interrupts._on_stop_signal(signal.SIGINT, None)
    interrupts.install()
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGINT)
        _spin(1.0)


def test_sigterm_and_sighup_stop_as_ctrl_c_and_finish_gives_their_handlers_back() -> None:
    """SIGTERM and SIGHUP raise the same clean stop as Ctrl-C, named by the signal (exit
    128 + its number in cli); once the command is over their earlier handlers are back, so a
    process that ran rlfd in-process (a test runner) still ends on SIGTERM."""
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGALRM, signal.SIGTERM,
                                            signal.SIGHUP)}
    mine = lambda signum, frame: None  # noqa: E731 - a handler to be given back
    signal.signal(signal.SIGTERM, mine)
    try:
        for sig, word in ((signal.SIGTERM, "terminated (SIGTERM)"),
                          (signal.SIGHUP, "hung up (SIGHUP")):
            interrupts.install()
            interrupts.pressed = False
            with pytest.raises(KeyboardInterrupt):
                os.kill(os.getpid(), sig)
                _spin(1.0)
            assert interrupts.stop_signal() == sig
            assert interrupts.stopped_by().startswith(word)
            interrupts.finish()
            assert signal.getsignal(signal.SIGTERM) is mine
            assert signal.getsignal(signal.SIGHUP) is old[signal.SIGHUP]
        interrupts.install()  # a new command: SIGINT until told otherwise
        assert interrupts.stop_signal() == signal.SIGINT
        assert interrupts.stopped_by() == "interrupted"
        interrupts.finish()
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        for s, handler in old.items():
            signal.signal(s, handler)
        interrupts.pressed = False


def test_a_sigterm_or_sighup_ignored_at_start_stays_ignored() -> None:
    """``nohup rlfd ...`` starts rlfd with SIGHUP ignored (a supervisor may do the same with
    SIGTERM): install() leaves such a signal ignored, so a closed terminal does not stop the
    batch (review: nohup'd record stopped with 129)."""
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGALRM, signal.SIGTERM,
                                            signal.SIGHUP)}
    try:
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
        interrupts.install()
        interrupts.pressed = False
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) is interrupts._on_stop_signal
        os.kill(os.getpid(), signal.SIGHUP)
        assert not _raised_within(0.05)
        interrupts.finish()
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        for s, handler in old.items():
            signal.signal(s, handler)
        interrupts._previous.clear()
        interrupts.pressed = False


def test_a_working_copy_a_ctrl_c_removed_is_that_interrupt(tmp_path, handlers) -> None:
    """A Ctrl-C removes the working copies before it is raised; when Python drops the raise
    (in a finaliser) the commit finds its copy gone: that is the interrupt (exit 130), not a
    write failure (CI saw exit 5, "cannot write the session: No such file or directory")."""
    from rlfd_cli.files.session_store import _rename_into_place

    target = tmp_path / "S.h5"
    interrupts.pressed = True
    with pytest.raises(KeyboardInterrupt):
        _rename_into_place(tmp_path / ".S.h5.1.tmp", target, "S.h5: record")
    interrupts.pressed = False
    with pytest.raises(FileNotFoundError):  # without a Ctrl-C it is the error it is
        _rename_into_place(tmp_path / ".S.h5.1.tmp", target, "S.h5: record")
    assert not target.exists()

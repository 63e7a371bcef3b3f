"""Issue 19, class "a Ctrl-C leaves a working copy behind": every moment, deterministically.

The random-moment suite (tests/test_crash_safety.py) sends SIGINT at a random time: it found
a window (a Ctrl-C raised inside a writer's own clean-up skips the removal of its working
copy) one run in N, so it could neither show the window closed nor stay deterministic. Here
the Ctrl-C is raised, through rlfd's real handler (``interrupts._on_stop_signal``), at every line
the commit path executes in the modules that make and remove working copies (the session
writer, atomic output files, the interrupt module itself): line event k of the clean run for
each chosen k (below).
A line where the handler defers (inside a callback HDF5 makes) raises at the next line where
it may, as the retry timer does. After each interrupted commit: no working copy, the session
is either unchanged or holds the whole change, and the interrupt reports the commit exactly
when the rename happened.

Which lines: by default one Ctrl-C at the first and at the last line event of every distinct
*call path* (the traced frames' (file, line) from the innermost out), so every line of the
commit path in every context it runs in, and every loop's first and last pass; a loop's
middle passes repeat a call path already interrupted. ``RLFD_FULL=1`` interrupts at every
line event (all ~2200 of them, as before).
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path

import h5py
import pytest

from rlfd_cli import interrupts
from rlfd_cli.files import atomic, audit, kernel_copy, opening, sealing, session_store
from rlfd_cli.files.session_store import SessionWriter

#: The commit path (session_store and what it was split into: the kernel copy, sealing, the
#: audit log, opening), output files and the interrupt machinery.
TRACED = {m.__file__ for m in (session_store, kernel_copy, sealing, audit, opening, atomic,
                               interrupts)}
#: Every traced line event, not one per call path's first and last (see the docstring).
EVERY_LINE = os.environ.get("RLFD_FULL") == "1"


class Injector:
    """Raise a Ctrl-C at the ``at``-th traced line event (or the next one where rlfd's handler
    raises at once); ``at`` = 0 never raises (counts the events)."""

    active: Injector | None = None

    def __init__(self, at: int, *, armed: bool = True) -> None:
        self.at = at
        self.count = 0
        self.fired = False
        self.armed = armed
        #: The call path of each counted line event (kept by the counting run, ``at`` = 0).
        self.paths: list[tuple[tuple[str, int], ...]] = []
        Injector.active = self

    def __call__(self, frame, event, arg):  # global trace function
        return self.local if frame.f_code.co_filename in TRACED else None

    def local(self, frame, event, arg):
        if event == "line" and self.armed and not self.fired:
            self.count += 1
            if not self.at:
                self.paths.append(call_path(frame))
            if self.at and self.count >= self.at and not interrupts.unsafe(frame):
                self.fired = True
                interrupts._on_stop_signal(signal.SIGINT, frame)  # raises KeyboardInterrupt
        return self.local


def call_path(frame) -> tuple[tuple[str, int], ...]:
    """(file, line) of ``frame`` and of each traced frame it was called from, innermost
    first."""
    out = []
    while frame is not None:
        if frame.f_code.co_filename in TRACED:
            out.append((frame.f_code.co_filename, frame.f_lineno))
        frame = frame.f_back
    return tuple(out)


def moments(paths: list[tuple[tuple[str, int], ...]], *, every: bool = EVERY_LINE) -> list[int]:
    """The line events (1-based) to interrupt at: all of them with ``every``, else the first
    and the last event of each distinct call path."""
    if every:
        return list(range(1, len(paths) + 1))
    first: dict[tuple[tuple[str, int], ...], int] = {}
    last: dict[tuple[tuple[str, int], ...], int] = {}
    for k, path in enumerate(paths, 1):
        first.setdefault(path, k)
        last[path] = k
    return sorted(set(first.values()) | set(last.values()))


def _note(session: Path) -> str | None:
    """What the session's last whole commit wrote (None: no session)."""
    if not session.exists():
        return None
    with h5py.File(session, "r") as h5:
        return str(h5.attrs["note"])


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def _create(session: Path) -> None:
    """A writer creating a session (traced from the start)."""
    with SessionWriter(session, ["test"]) as writer, \
            writer.change("create", "a new session", patient_id="P1") as h5:
        h5.attrs["note"] = "first"


def _append(session: Path) -> None:
    """A commit on an existing session (the kernel copy, HDF5 appending in place): the
    second change of a writer, whose first one created the session (untraced)."""
    with SessionWriter(session, ["test"]) as writer:
        with writer.change("create", "a new session", patient_id="P1") as h5:
            h5.attrs["note"] = "first"
        assert Injector.active is not None
        Injector.active.armed = True
        with writer.change("note", "a change") as h5:
            h5.attrs["note"] = "second"


def _output(session: Path) -> None:
    atomic.write_atomic(session.with_name("out.json"), b"{}")


#: operation -> (traced from the start, the note of its traced commit, commits before it)
OPERATIONS = {_create: (True, "first", 0), _append: (False, "second", 1),
              _output: (True, None, 0)}


def _interrupt_everywhere(tmp_path: Path, operation: Callable[[Path], None],
                          ) -> tuple[int, int, int]:
    """Run ``operation`` once per chosen traced line (:func:`moments`) with a Ctrl-C there;
    (lines, lines interrupted at, commits seen)."""
    armed, note, earlier = OPERATIONS[operation]

    def fresh(k: int) -> Path:
        folder = tmp_path / f"r{k}"
        folder.mkdir()
        return folder / "s.h5"

    counter = Injector(0, armed=armed)
    sys.settrace(counter)
    try:
        operation(fresh(0))
    finally:
        sys.settrace(None)
    total, seen = counter.count, 0
    assert total > 20 and len(counter.paths) == total, total
    chosen = moments(counter.paths)
    for k in chosen:
        session = fresh(k)
        commits_before = len(interrupts._COMMITTED)
        sys.settrace(Injector(k, armed=armed))
        try:
            operation(session)
        except KeyboardInterrupt:
            pass
        except Exception as exc:  # how the CLI sees it: exit 130 (rlfd_cli.cli.run)
            assert interrupts.caused_by_ctrl_c(exc), f"Ctrl-C at traced line {k}: {exc!r}"
        finally:
            sys.settrace(None)
            interrupts.pressed = False
        where = f"Ctrl-C at traced line {k} of {total}"
        assert _leftovers(session.parent) == [], where
        if note is not None:
            reported = len(interrupts._COMMITTED) - commits_before - earlier
            committed = _note(session) == note
            assert reported == int(committed), \
                f"{where}: committed {committed}, reported {reported} commit(s)"
            seen += reported
    return total, len(chosen), seen


@pytest.fixture
def no_alarm():
    old = signal.getsignal(signal.SIGALRM)
    signal.signal(signal.SIGALRM, signal.SIG_IGN)  # a deferred Ctrl-C's timer: not needed
    yield
    signal.setitimer(signal.ITIMER_REAL, 0)
    signal.signal(signal.SIGALRM, old)
    interrupts.pressed = False


@pytest.mark.slow
@pytest.mark.parametrize("operation", list(OPERATIONS), ids=lambda f: f.__name__[1:])
def test_ctrl_c_at_every_line_leaves_no_working_copy(tmp_path, no_alarm, operation):
    name = operation.__name__[1:]
    total, tried, seen = _interrupt_everywhere(tmp_path, operation)
    print(f"\n{name}: Ctrl-C at {tried} of {total} traced lines (every call path's first "
          f"and last), no working copy left; {seen} interrupted runs had committed first")


def test_moments_are_each_call_paths_first_and_last_line():
    a, b, c = ((("f", 1),), (("f", 2), ("g", 9)), (("f", 3),))
    # a loop over b, c three times between two a's
    paths = [a, b, c, b, c, b, c, a]
    assert moments(paths, every=False) == [1, 2, 3, 6, 7, 8]
    assert moments(paths, every=True) == list(range(1, 9))
    # the same line reached from another caller is another path
    assert len(moments([(("f", 2), ("g", 9)), (("f", 2), ("h", 4))], every=False)) == 2


def test_kept_note_names_the_last_commit(monkeypatch):
    monkeypatch.setattr(interrupts, "_COMMITTED", [])
    assert interrupts.kept_note() == "everything committed before is kept"
    interrupts.committed("s.h5: fit")
    assert interrupts.kept_note() == "committed before the interrupt and kept: s.h5: fit"
    interrupts.committed("s.h5: assist")
    assert "s.h5: assist (2 commits)" in interrupts.kept_note()

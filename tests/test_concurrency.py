"""Concurrency: several processes on one session.

* A second writer is refused at once (exit 3, one line "session is in use ...", naming the
  holder) while the first runs to completion; writers started together are serialised.
* Readers (``rlfd inspect --json``, ``read_session`` + verify()) during a long ``record``
  always see a complete, verifiable state whose trial count only grows (or an explicit
  in-use message), never a traceback or a corrupt read; a reader holding the file open
  across commits keeps reading its (old, complete) snapshot.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from hardening_helpers import (
    DEADLINE_S,
    State,
    check_transition,
    count_from_env,
    has_traceback,
    holds_lock,
    lock_file,
    read_state,
    record_args,
    run,
    run_here_ok,
    run_ok,
    start,
    wait_until,
)
from rlfd_cli.files.session import read_session
from rlfd_cli.files.verification import verify_session

pytestmark = pytest.mark.slow

SESSION = "S.h5"
LONG = 20  # trials of the long first writer (it must outlast two refused processes)
#: Trials of the writer the readers read during (RLFD_READER_TRIALS; default 10, RLFD_FULL=1:
#: 20): every commit is a moment a read can overlap, and the readers' checks are the same.
READ_DURING = count_from_env("RLFD_READER_TRIALS", 10, 20)


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("concurrency-base")
    run_here_ok(*record_args(SESSION, 2), cwd=folder)
    return folder / SESSION


def _copy(base: Path, folder: Path, name: str = SESSION) -> Path:
    shutil.copyfile(base, folder / name)
    return folder / name


def _finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=DEADLINE_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, out, err


def _assert_in_use(rc: int, out: str, err: str, holder: int | None = None) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 3, (rc, err)
    assert not has_traceback(err), err
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "session is in use" in lines[0], err
    if holder is not None:
        assert f"pid {holder}" in lines[0], err
    assert out == ""


def test_second_writer_is_refused_at_once_while_the_first_completes(base: Path,
                                                                    tmp_path: Path) -> None:
    session = _copy(base, tmp_path)
    before = read_state(session)
    first = start(*record_args(SESSION, LONG, profile=False), cwd=tmp_path)
    try:
        wait_until(lambda: holds_lock(session, first.pid) or first.poll() is not None,
                   "the first writer to take the lock")
        assert first.poll() is None, "the first writer finished before it could be contended"
        others = {"fit": ["fit", SESSION],
                  "record": record_args(SESSION, 1, profile=False)}
        launched = {name: (time.monotonic(), start(*args, cwd=tmp_path))
                    for name, args in others.items()}
        refused = {}
        for name, (t0, proc) in launched.items():
            rc, out, err = _finish(proc)
            refused[name] = (rc, out, err, time.monotonic() - t0, proc.pid)
        first_still_running = first.poll() is None
    finally:
        rc_first, out_first, err_first = _finish(first)
    for rc, out, err, _, _ in refused.values():
        _assert_in_use(rc, out, err, holder=first.pid)
    assert first_still_running, "a refusal came back only after the first writer finished"
    assert rc_first == 0, err_first
    assert len(out_first.splitlines()) == LONG
    after = read_state(session)
    check_transition(before, after, "record", max_commits=LONG, min_commits=LONG)
    pids = {e["pid"] for e in after.entries[len(before.entries):]}
    assert pids == {first.pid}, "a refused process committed something"
    print(f"\nrefused while a {LONG}-trial record ran: " + ", ".join(
        f"{name} in {r[3]:.2f} s" for name, r in refused.items()))


def test_writers_started_together_are_serialised(base: Path, tmp_path: Path) -> None:
    session = _copy(base, tmp_path)
    before = read_state(session)
    procs = [start(*record_args(SESSION, 1, profile=False), cwd=tmp_path) for _ in range(4)]
    results = [_finish(p) for p in procs]
    ok = [r for r in results if r[0] == 0]
    for rc, out, err in results:
        if rc != 0:
            _assert_in_use(rc, out, err)
    assert ok, "no writer got the lock"
    after = read_state(session)
    # a writer that started after another had finished records too: each its trial 0
    commits = check_transition(before, after, "record", max_commits=4, min_commits=len(ok),
                               per_command=1)
    assert commits == len(ok)
    assert not list(tmp_path.glob(".*.tmp"))


def _inspect_loop(stop: threading.Event, folder: Path, results: list) -> None:
    verify = False
    while not stop.is_set():
        args = ["inspect", SESSION, "--json"] + (["--verify"] if verify else [])
        t0 = time.monotonic()
        done = run(*args, cwd=folder)
        results.append((t0, time.monotonic(), done.returncode, done.stdout, done.stderr))
        verify = not verify


def test_readers_during_a_write_see_only_complete_states(base: Path, tmp_path: Path) -> None:
    import json

    session = _copy(base, tmp_path)
    before = read_state(session)
    reads: list[tuple[float, float, State]] = []
    inspections: list[tuple[float, float, int, str, str]] = []
    stop = threading.Event()
    reader_thread = threading.Thread(target=_inspect_loop, args=(stop, tmp_path, inspections))
    writer = start(*record_args(SESSION, READ_DURING, profile=False), cwd=tmp_path)
    reader_thread.start()
    held_ctx = read_session(session)  # a reader that keeps the file open across commits
    held = held_ctx.__enter__()
    try:
        held_trials = len(held.trial_names())
        held_audit = len(held.audit())
        while writer.poll() is None:
            t0 = time.monotonic()
            state = read_state(session)  # verify() clean, nothing partial, audit == commits
            reads.append((t0, time.monotonic(), state))
        # The open handle still reads its own snapshot, complete and verifiable.
        assert verify_session(held) == []
        assert len(held.trial_names()) == held_trials
        assert len(held.audit()) == held_audit
        held.trials()
    finally:
        held_ctx.__exit__(None, None, None)
        stop.set()
        rc, _, err = _finish(writer)
        reader_thread.join(timeout=DEADLINE_S)
    assert rc == 0, err
    final = read_state(session)
    check_transition(before, final, "record", max_commits=READ_DURING, min_commits=READ_DURING)
    assert final.n_trials > held_trials, "the reads did not overlap the writes"

    counts = [state.n_trials for _, _, state in reads]
    assert counts == sorted(counts), f"trial count went backwards: {counts}"
    for _, _, state in reads:
        assert before.n_trials <= state.n_trials <= final.n_trials
        check_transition(before, state, "record", max_commits=READ_DURING)
    seen = set(counts)
    for t0, t1, rc_i, out, err_i in inspections:
        assert not has_traceback(err_i), err_i
        if rc_i == 3:  # allowed: an explicit in-use message
            assert "session is in use" in err_i
            continue
        assert rc_i == 0, (rc_i, err_i)
        doc = json.loads(out)
        n = len(doc["trials"])
        assert len(doc["audit"]) == n, "inspect saw trials without their audit entries"
        if "verify" in doc:
            assert doc["verify"]["ok"] is True and doc["verify"]["problems"] == []
        lower = max([s.n_trials for a, b, s in reads if b < t0], default=before.n_trials)
        upper = min([s.n_trials for a, b, s in reads if a > t1], default=final.n_trials)
        assert lower <= n <= upper, (lower, n, upper)
        seen.add(n)
    assert len(seen) >= 2, f"every read saw the same state {seen}: no read during a write"
    print(f"\nduring a {READ_DURING}-trial record: {len(reads)} read_session+verify reads, "
          f"{len(inspections)} inspect runs, trial counts seen {sorted(seen)}")


# -- known bug, pinned precisely -----------------------------------------------------------
def _finished_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


@pytest.mark.parametrize(("name", "copy", "owner"), [
    ("S.h5", ".S.h5.old.{pid}.tmp", "S.h5.old"),  # another session's copy: must survive
    ("S[1].h5", ".S1.h5.{pid}.tmp", "S1.h5"),  # another session's copy: must survive
    ("S[1].h5", ".S[1].h5.{pid}.tmp", None),  # this session's stale copy: must go
], ids=["longer-name", "bracket-other", "bracket-own"])
def test_stale_copy_cleanup_touches_only_this_sessions_copies(
        base: Path, tmp_path: Path, name: str, copy: str, owner: str | None) -> None:
    _copy(base, tmp_path, name)
    fd = None
    if owner is not None:  # this test process plays the other session's live writer
        _copy(base, tmp_path, owner)
        fd = os.open(lock_file(tmp_path / owner), os.O_RDWR | os.O_CREAT, 0o644)
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        pid = os.getpid()
    else:
        pid = _finished_pid()  # a writer that is gone
    working = tmp_path / copy.format(pid=pid)
    shutil.copyfile(base, working)
    try:
        run_ok(*record_args(name, 1, profile=False), cwd=tmp_path)
        if owner is not None:
            assert working.exists(), f"{working.name} of a live writer of {owner} was deleted"
        else:
            assert not working.exists(), f"stale {working.name} was not removed"
    finally:
        if fd is not None:
            os.close(fd)


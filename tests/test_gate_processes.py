"""Issue 19, real processes: workers die with their parent and never keep the session locked.

Class "workers outlive their parent": every batch command forks through one pool
(:mod:`rlfd_cli.workflow.batch_pool`); here ``rlfd check`` (which had its own pool) is killed
by each of SIGTERM, SIGHUP and SIGKILL while its workers simulate. Each worker must be gone
within 1 s of its parent's death, no worker may hold the lock file open at any time, and the
next writer must get the lock. The earlier suites (tests/test_adversarial_processes.py) killed
``rlfd report`` only, whose pool already did this; ``check`` used another pool and no lock
was ever looked for in a worker.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from hardening_helpers import alive, children, cli_env, lock_file, two_demo_fit
from hardening_helpers import cli as cli_argv


@pytest.fixture(scope="module")
def fitted(tmp_path_factory) -> Path:
    return two_demo_fit(tmp_path_factory.mktemp("fitted"))


def _open_files(pid: int) -> set[str]:
    names = set()
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            with contextlib.suppress(OSError):
                names.add(os.readlink(f"/proc/{pid}/fd/{fd}"))
    except OSError:
        pass
    return names


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL],
                         ids=lambda s: signal.Signals(s).name)
def test_check_workers_die_with_their_parent_and_hold_no_lock(tmp_path, fitted, sig):
    session = tmp_path / "s.h5"
    session.write_bytes(fitted.read_bytes())
    # The signal's default action in the child, whatever this process inherited (under
    # nohup SIGHUP is ignored, and a child would ignore it too: no death to test).
    proc = subprocess.Popen(cli_argv("check", "s.h5", "--runs", "3000", "--workers", "2"),
                            cwd=tmp_path, env=cli_env(), stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            preexec_fn=None if sig == signal.SIGKILL else
                            lambda: signal.signal(sig, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        workers: set[int] = set()
        while time.monotonic() < deadline and len(workers) < 2:
            workers = {w for w in children(proc.pid) if alive(w)}
            time.sleep(0.02)
        assert len(workers) >= 2, "the check started no workers"
        time.sleep(0.3)  # the workers are simulating
        lock = str(lock_file(session).resolve())
        assert lock in _open_files(proc.pid)  # the parent holds the lock ...
        for worker in workers:  # ... no worker has the descriptor
            assert lock not in _open_files(worker), f"worker {worker} holds the lock file"
        proc.send_signal(sig)
        proc.wait(timeout=30)
        died = time.monotonic()
        while time.monotonic() < died + 1.0 and any(alive(w) for w in workers):
            time.sleep(0.01)
        assert not [w for w in workers if alive(w)], \
            f"workers outlived their parent ({signal.Signals(sig).name}) by more than 1 s"
        with open(lock_file(session), "rb") as handle:  # the next writer gets the lock
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

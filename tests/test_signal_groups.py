"""Stop signals sent to the whole process group (Ctrl-C in a terminal, a closed terminal,
``kill -TERM -PGID``) reach rlfd's worker processes as well as rlfd. Found by a probe of
round 8: the fit's EM workers took them and the fit then waited for their results for ever,
holding the session's lock; a closed terminal gave exit 120 (the final flush raised EIO);
a stop inside matplotlib's PDF writer was reported as a bug."""

from __future__ import annotations

import os
import pty
import signal
import subprocess
import time
from pathlib import Path

import pytest

from conftest import run_cli
from hardening_helpers import cli, cli_env, stale_copies

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "profiles" / "paper.yaml"
TASK = ROOT / "sample_data" / "task_two_gaps.yaml"


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(c) for c in text.split()]


@pytest.mark.slow
def test_a_group_sigterm_during_a_parallel_fit_stops_it(tmp_path: Path) -> None:
    session = tmp_path / "S.h5"
    done = run_cli("record", session, "--profile", PROFILE, "--task", TASK, "--trials", "10",
                   "--seed", "3", "-q")
    assert done.returncode == 0, done.stderr
    proc = subprocess.Popen(cli("fit", session), cwd=tmp_path, env=cli_env(),
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while not _children(proc.pid) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert _children(proc.pid), "the fit started no worker process (too few demonstrations?)"
    time.sleep(0.3)  # the workers are fitting
    os.killpg(proc.pid, signal.SIGTERM)
    try:
        _, stderr = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        raise AssertionError("the fit hung after a SIGTERM to its process group") from None
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr and stderr.strip().startswith("terminated (SIGTERM)")
    assert stale_copies(session) == []
    assert run_cli("note", session, "after the stop").returncode == 0  # the lock is free


@pytest.mark.slow
def test_a_closed_terminal_stops_with_129(tmp_path: Path) -> None:
    """rlfd on a pseudo-terminal as its controlling terminal; the terminal is closed mid
    record: SIGHUP, exit 129 (the message cannot be shown on a terminal that is gone)."""
    session = tmp_path / "S.h5"
    argv = [str(a) for a in cli("record", session, "--profile", PROFILE, "--task", TASK,
                                "--trials", "30", "--seed", "2")]
    env = cli_env()
    pid, master = pty.fork()
    if pid == 0:  # the child: rlfd on the terminal; it never returns into pytest
        try:
            os.chdir(tmp_path)
            os.execve(argv[0], argv, env)
        finally:
            os._exit(127)
    seen = b""
    try:
        deadline = time.monotonic() + 120
        while not session.exists() and time.monotonic() < deadline:
            try:
                seen += os.read(master, 4096)  # keep the terminal drained
            except OSError:
                break
        time.sleep(0.2)
    finally:
        os.close(master)  # the terminal goes away: the kernel sends SIGHUP
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 129, seen.decode(errors="replace")
    assert stale_copies(session) == []
    assert run_cli("inspect", session, "--verify", "-q").returncode == 0


def test_workers_are_forked_with_the_stop_signals_blocked_and_ignore_them() -> None:
    """Inside stop_signals_blocked this thread has the stop signals blocked (a child forked
    there starts so), and the mask is restored after; a batch worker and an EM pool worker
    have them ignored and unblocked (the pool's workers die at SIGTERM, its terminate())."""
    from rlfd_cli import interrupts
    from rlfd_cli.workflow.batch_pool import run_jobs

    stops = set(interrupts.STOP_SIGNALS)
    before = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    with interrupts.stop_signals_blocked():
        assert stops <= set(signal.pthread_sigmask(signal.SIG_BLOCK, []))
    assert signal.pthread_sigmask(signal.SIG_BLOCK, []) == before
    ignored = [int(signal.SIG_IGN)] * 3
    assert run_jobs(_worker_state, [(), ()], 2) == [(ignored, [])] * 2
    with interrupts.worker_pool(2) as pool:
        pool_state = pool.map(_worker_state, [(), ()])
    pool_ignored = [int(signal.SIG_IGN), int(signal.SIG_DFL), int(signal.SIG_IGN)]
    assert pool_state == [(pool_ignored, [])] * 2


def _worker_state(*_: object) -> tuple[list[int], list[int]]:
    from rlfd_cli import interrupts

    handlers = [int(signal.getsignal(s)) for s in (signal.SIGINT, signal.SIGTERM,
                                                   signal.SIGHUP)]
    blocked = sorted(int(s) for s in signal.pthread_sigmask(signal.SIG_BLOCK, [])
                     if s in interrupts.STOP_SIGNALS)
    return handlers, blocked


def test_a_stop_inside_the_pdf_writer_is_a_stop_not_a_bug(tmp_path: Path,
                                                          monkeypatch) -> None:
    from rlfd_cli import interrupts
    from rlfd_cli.report import cohort, pdf

    def half_written(*args, **kwargs):
        raise ValueError("No offset for object 9 (page contents)")

    monkeypatch.setattr(pdf, "write_pdf", half_written)
    monkeypatch.setattr(interrupts, "pressed", True)
    with pytest.raises(KeyboardInterrupt):
        cohort.report_one(ROOT / "sample_data" / "session.h5", tmp_path, "s", False)
    assert list(tmp_path.iterdir()) == []

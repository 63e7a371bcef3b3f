"""Worker processes for batch commands that survive the death of a worker and never outlive
their parent.

* Each worker has its own pipe, so when one dies (killed, out of memory) the job it held is
  known exactly: that job is reported as failed, a new worker takes its place, and every
  other job finishes.
* Workers exit when the parent dies: on Linux the kernel sends them SIGKILL
  (``PR_SET_PDEATHSIG``); elsewhere, and for a parent that died before that was set, a
  watchdog thread checks the parent once a second. A worker blocked on its pipe also ends
  when the pipe closes.
* Workers ignore Ctrl-C, SIGTERM and SIGHUP (a signal sent to the whole process group
  reaches them too); on such a stop the parent hands out no more jobs, lets the ones in
  flight finish, then raises KeyboardInterrupt.
* Workers are forked, possibly while the parent's progress bar thread runs: they write to
  the process's own stdout and stderr, never through the bar's redirection (whose lock a
  fork can leave held).
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

from rlfd_cli import errors, interrupts

PR_SET_PDEATHSIG = 1
WATCHDOG_PERIOD_S = 1.0


@dataclass
class WorkerDied:
    """What a job returns when its worker process died while running it."""

    index: int
    exitcode: int | None

    def describe(self) -> str:
        return f"the worker process reporting it {self.how()}; the other sessions were finished"

    def how(self) -> str:
        """How the worker ended, e.g. "was killed by SIGKILL (out of memory?)"."""
        code = self.exitcode
        if code is not None and code < 0:
            name = signal.Signals(-code).name if -code in signal.Signals._value2member_map_ \
                else f"signal {-code}"
            how = f"was killed by {name}"
            if -code == signal.SIGKILL:
                how += " (out of memory?)"
        else:
            how = f"exited with status {code}"
        return how


def exit_with_parent(parent_pid: int) -> None:
    """Make this process end when ``parent_pid`` does (call first thing in a worker)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent died before the line above
        os._exit(1)

    def watchdog() -> None:
        while True:
            time.sleep(WATCHDOG_PERIOD_S)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watchdog, name="rlfd-parent-watchdog", daemon=True).start()


def _worker(conn: Connection, function: Callable[..., Any], parent_pid: int) -> None:
    # A worker is forked (it inherits imports and settings) while the parent may run a
    # progress bar, whose refresh thread redirects sys.stdout/sys.stderr through a lock it
    # holds while drawing. A fork at that moment leaves the lock held for good in the child
    # (the thread that held it does not exist there): its first warning would block forever
    # and the batch with it. Workers write to the process's own streams instead.
    if sys.__stdout__ is not None and sys.__stderr__ is not None:
        sys.stdout, sys.stderr = sys.__stdout__, sys.__stderr__
    interrupts.ignore_stop_signals()  # first: forked with them blocked
    exit_with_parent(parent_pid)
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            os._exit(0)
        if message is None:
            os._exit(0)
        index, args = message
        try:
            reply: tuple = ("ok", index, function(*args))
        except errors.RlfdError as exc:
            reply = ("rlfd", index, type(exc).__name__, str(exc))
        except BaseException as exc:  # a bug: the parent reports it as an internal error
            reply = ("bug", index, type(exc).__name__, str(exc)[:500])
        try:
            conn.send(reply)
        except (EOFError, OSError):
            os._exit(0)


@dataclass
class _Worker:
    process: Any
    conn: Connection
    job: int | None = None


def run_jobs(function: Callable[..., Any], jobs: Sequence[tuple], workers: int, *,
             progress: Callable[[Iterable[Any], int], Iterable[Any]] = lambda x, n: x,
             meanwhile: Callable[[], None] | None = None,
             finish_in_flight: bool = True,
             on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
    """``function(*job)`` for every job in ``workers`` processes; results in job order. A
    job whose worker died gives a :class:`WorkerDied`. An RlfdError raised by a job stops
    the batch (after the jobs in flight) and is raised here. On a stop (Ctrl-C, SIGTERM,
    SIGHUP) no more jobs are handed out and the KeyboardInterrupt is raised here: after the
    jobs in flight have finished (each writes its own output), or at once, the workers
    killed, with ``finish_in_flight`` False (a batch whose results a stop throws away, e.g.
    a check's runs). ``on_result(index, result)`` is called here as each job's result
    arrives (so a stop can name what was finished). ``meanwhile``: work of this
    process's own, done once the first jobs are handed out (so on another core than the
    workers' while they run); an exception from it ends the batch at once (the workers are
    killed: their results would be thrown away) and is raised here."""
    context = multiprocessing.get_context("fork")  # workers inherit imports and state
    parent = os.getpid()
    results: list[Any] = [None] * len(jobs)
    pending = deque(range(len(jobs)))
    pool: list[_Worker] = []
    failure: BaseException | None = None

    def start() -> _Worker:
        ours, theirs = context.Pipe()
        process = context.Process(target=_worker, args=(theirs, function, parent),
                                  daemon=True)
        with interrupts.stop_signals_blocked():  # none may reach it before it ignores them
            process.start()
        theirs.close()
        return _Worker(process, ours)

    def finish(worker: _Worker, reply: tuple) -> None:
        nonlocal failure
        kind, index = reply[0], reply[1]
        worker.job = None
        if kind == "ok":
            results[index] = reply[2]
            if on_result is not None:
                on_result(index, reply[2])
            return
        if failure is None:
            cls = getattr(errors, reply[2], None)
            failure = (cls(reply[3]) if kind == "rlfd" and isinstance(cls, type)
                       else RuntimeError(f"{reply[2]}: {reply[3]}"))
        pending.clear()

    try:
        pool = [start() for _ in range(max(1, min(workers, len(jobs))))]
        if meanwhile is not None:
            _hand_out(pool, jobs, pending)
            try:
                meanwhile()
            except BaseException:
                for worker in pool:
                    worker.process.kill()
                raise
        for _ in progress(range(len(jobs)), len(jobs)):
            try:
                _step(pool, jobs, pending, results, start, finish)
            except KeyboardInterrupt:
                pending.clear()
                failure = failure or KeyboardInterrupt()
                if not finish_in_flight:
                    for worker in pool:
                        worker.process.kill()
                    break
                while any(w.job is not None for w in pool):
                    with contextlib.suppress(KeyboardInterrupt):
                        _step(pool, jobs, pending, results, start, finish)
                break
            if failure is not None and not any(w.job is not None for w in pool):
                break
    finally:
        _shutdown(pool)
    if failure is not None:
        raise failure
    return results


def _step(pool: list[_Worker], jobs: Sequence[tuple], pending: deque, results: list[Any],
          start: Callable[[], _Worker], finish: Callable[[_Worker, tuple], None]) -> None:
    """Hand out jobs to idle workers, then wait for one job to end (done or worker died)."""
    _hand_out(pool, jobs, pending)
    busy = [w for w in pool if w.job is not None]
    if not busy:
        return
    ready = wait([w.conn for w in busy] + [w.process.sentinel for w in busy])
    for worker in busy:
        if worker.conn in ready:
            try:
                finish(worker, worker.conn.recv())
                return
            except (EOFError, OSError):
                pass  # the worker died: handled below
        if worker.conn in ready or worker.process.sentinel in ready:
            worker.process.join(timeout=5)
            job = worker.job
            assert job is not None  # only workers with a job are waited on
            results[job] = WorkerDied(job, worker.process.exitcode)
            worker.job = None
            with contextlib.suppress(OSError):
                worker.conn.close()
            pool[pool.index(worker)] = start()
            return


def _hand_out(pool: list[_Worker], jobs: Sequence[tuple], pending: deque) -> None:
    """Give each idle worker the next pending job."""
    for worker in pool:
        if worker.job is None and pending:
            index = pending.popleft()
            worker.job = index
            with contextlib.suppress(OSError):  # it died: its sentinel says so in _step,
                worker.conn.send((index, jobs[index]))  # and the job is reported as such


def _shutdown(pool: list[_Worker]) -> None:
    for worker in pool:
        with contextlib.suppress(OSError, ValueError):
            worker.conn.send(None)
    deadline = time.monotonic() + 10
    for worker in pool:
        worker.process.join(timeout=max(0.0, deadline - time.monotonic()))
        if worker.process.is_alive():
            worker.process.kill()
            worker.process.join(timeout=5)
        with contextlib.suppress(OSError):
            worker.conn.close()

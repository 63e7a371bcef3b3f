"""Crash safety: SIGKILL and Ctrl-C (SIGINT) at random moments of record, fit and assist.

After every signal the session must open, verify() clean (every checksum, the audit chain),
hold everything committed before the command bit for bit, show only whole commits (each
equal to the uninterrupted reference run's, one audit entry each), and the next command
must work and remove the killed writer's stale temp copy.

Counts: RLFD_KILLS (default 12, RLFD_FULL=1: 60) SIGKILLs and RLFD_SIGINTS (default 6,
RLFD_FULL=1: 18) SIGINTs, shared equally by the three commands. RLFD_SEED picks the moments
(a failure names its moment). Kill moments are uniform over the command's measured duration
(scaled by the current pace of the machine), or
bursts at commit points: the k-th appearance of the writer's ``.S.h5.<pid>.tmp`` copy (plus
a random delay within the measured commit window), or its k-th disappearance (the rename).

The sessions are of the short task (hardening_helpers.SHORT_TASK: the bundled layout with a
2 s movement): what is shown is the commit path under signals, the same on any task, and a
fit or assist of it costs about half the CPU of the bundled 10 s task's.
"""

from __future__ import annotations

import functools
import os
import random
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

import hardening_helpers
from hardening_helpers import (
    FULL,
    SHORT_TASK,
    Plan,
    State,
    Watch,
    by_index,
    check_transition,
    cli_env,
    copy_session,
    count_from_env,
    folder_files,
    has_traceback,
    inspect_json,
    per_command,
    read_state,
    run_here,
    run_here_ok,
    signame,
    stale_copies,
    temp_copy,
    watch,
)

pytestmark = pytest.mark.slow

record_args = functools.partial(hardening_helpers.record_args, task=SHORT_TASK)

KILLS = count_from_env("RLFD_KILLS", 12, 60)
SIGINTS = count_from_env("RLFD_SIGINTS", 6, 18)
RNG_SEED = int(os.environ.get("RLFD_SEED", "20240611"))
PROMPT_S = 30.0  # a Ctrl-C'd command must be gone well within this (it takes ~0.1 s)
COMMANDS = ("record", "fit", "assist")
SESSION = "S.h5"


@dataclass
class Reference:
    """How one command behaves uninterrupted: its bases, duration and result."""

    command: str
    args: list[str]
    bases: list[Path | None]  # starting points, used in turn (None: no session yet)
    commits: int  # commits of one uninterrupted run
    per_commit: int  # trials or runs added by each commit
    watch: Watch
    items: dict[int, dict[str, str]] = field(default_factory=dict)  # run index -> datasets
    model: dict[str, str] | None = None
    recovery: list[str] = field(default_factory=list)  # the "next command"

    @property
    def commit_window(self) -> float:
        return max(self.watch.tmp_lifetimes, default=0.05)


@pytest.fixture(scope="module")
def references(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Reference]:
    """Base sessions and one measured, uninterrupted run of each command on them."""
    root = tmp_path_factory.mktemp("bases")
    (root / "base3").mkdir()
    run_here_ok(*record_args(SESSION, 3), cwd=root / "base3")
    base3 = root / "base3" / SESSION

    def measured(name: str, base: Path, args: list[str]) -> tuple[Watch, State, Path]:
        folder = root / name
        folder.mkdir()
        copy_session(base, folder / SESSION)
        seen = watch(args, folder, folder / SESSION, Plan("never"))
        assert _finished(seen.returncode, args), seen.stderr
        return seen, read_state(folder / SESSION), folder / SESSION

    rec_args = record_args(SESSION, 5)
    rec_watch, rec_state, _ = measured("record_ref", base3, rec_args)
    fit_args = ["fit", SESSION]
    fit_watch, fit_state, fitted = measured("fit_ref", base3, fit_args)
    assist_args = ["assist", "--unchecked", SESSION, "--trials", "3"]
    _, first_assist, assist_base = measured("assist_base", fitted, assist_args)
    assist_watch, assist_state, _ = measured("assist_ref", assist_base, assist_args)
    assert fit_state.model is not None
    refs = {
        "record": Reference("record", rec_args, [None, base3], 5, 1, rec_watch,
                            items=by_index(rec_state.trials["demonstrations"]),
                            recovery=record_args(SESSION, 1)),
        "fit": Reference("fit", fit_args, [base3, fitted], 1, 1, fit_watch,
                         model=fit_state.model.data, recovery=fit_args),
        "assist": Reference("assist", assist_args, [fitted, assist_base], 1, 3, assist_watch,
                            items=by_index(assist_state.runs) | by_index(first_assist.runs),
                            recovery=["assist", "--unchecked", SESSION, "--trials", "1"]),
    }
    for ref in refs.values():
        print(f"\nreference {ref.command}: {ref.watch.duration:.2f} s, lock after "
              f"{(ref.watch.lock_at or 0) - ref.watch.started:.2f} s, commit windows "
              f"{[round(x * 1000, 1) for x in ref.watch.tmp_lifetimes]} ms")
    return refs


class Pace:
    """How much slower than the reference the machine runs now (shared CI cores vary):
    the time each run takes to get its lock, relative to the reference run's."""

    def __init__(self, ref: Reference) -> None:
        self.ref_lock = max((ref.watch.lock_at or ref.watch.started) - ref.watch.started, 1e-3)
        self.factor = 1.0

    def update(self, seen: Watch) -> None:
        if seen.lock_at is not None:
            ratio = (seen.lock_at - seen.started) / self.ref_lock
            self.factor = min(max(0.5 * self.factor + 0.5 * ratio, 0.5), 5.0)


def _plan(rng: random.Random, ref: Reference, i: int, pace: Pace, *, sigint: bool) -> Plan:
    """Alternate uniform moments over the (pace-scaled) measured duration with bursts at
    commit points: the k-th copy's appearance (+ a delay within the commit window) or its
    rename."""
    k = rng.randint(1, ref.commits)
    choice = i % 4
    if choice in (0, 2):
        if sigint:  # after the lock: before it, Python is still starting (see xfail below)
            locked = (ref.watch.lock_at or ref.watch.started) - ref.watch.started
            span = (ref.watch.duration - locked) * pace.factor
            return Plan("time", at=rng.uniform(0, 1.1 * span), after_lock=True)
        return Plan("time", at=rng.uniform(0, 1.1 * ref.watch.duration * pace.factor))
    if choice == 1:
        window = ref.commit_window * pace.factor
        delay = 0.0 if rng.random() < 1 / 3 else rng.uniform(0, 1.5 * window)
        return Plan("appear", k=k, delay=delay)
    return Plan("gone", k=k)


def _min_commits(plan: Plan, seen: Watch, ref: Reference) -> int:
    """Commits that must be visible given what was seen before the signal."""
    if not seen.signalled:
        return ref.commits  # it finished on its own
    if plan.kind == "gone":
        return plan.k  # its k-th copy had been renamed over the session
    if plan.kind == "appear":
        return plan.k - 1
    return 0


def _start(folder: Path, base: Path | None) -> tuple[Path, State | None]:
    folder.mkdir()
    session = folder / SESSION
    copy_session(base, session)
    return session, (read_state(session) if base is not None else None)


def _check_recovery(ref: Reference, session: Path, before: State | None) -> None:
    """The next command succeeds, removes stale copies, and commits exactly once."""
    done = run_here(*ref.recovery, cwd=session.parent)
    assert _finished(done.returncode, ref.recovery), (ref.recovery, done.stderr)
    assert not has_traceback(done.stderr)
    assert stale_copies(session) == [], "the next writer left stale temp copies"
    assert folder_files(session.parent) <= {SESSION, f".{SESSION}.lock"}
    after = read_state(session)
    check_transition(before, after, ref.command, max_commits=1, min_commits=1,
                     reference=ref.items if ref.command == "record" else None,
                     reference_model=ref.model)


@pytest.mark.slow
@pytest.mark.parametrize("command", COMMANDS)
def test_sigkill_at_random_moments_loses_nothing(command: str, references: dict[str, Reference],
                                                 tmp_path: Path) -> None:
    ref = references[command]
    rng = random.Random(f"{RNG_SEED}-kill-{command}")
    n = per_command(KILLS)
    pace = Pace(ref)
    stats = {"killed": 0, "finished_first": 0, "stale_tmp": 0, "recovered": 0, "commits": [],
             "modes": {}}
    for i in range(n):
        plan = _plan(rng, ref, i, pace, sigint=False)
        base = ref.bases[i % len(ref.bases)]
        session, before = _start(tmp_path / f"{command}-{i:02d}", base)
        seen = watch(ref.args, session.parent, session, plan, signal.SIGKILL)
        pace.update(seen)
        where = f"{command} #{i} ({plan.describe()}, from {'nothing' if base is None else 'base'})"
        if seen.returncode == -signal.SIGKILL:
            stats["killed"] += 1
        else:
            assert _finished(seen.returncode, ref.args), (where, seen.returncode, seen.stderr)
            stats["finished_first"] += 1
        # No file but the session, its lock and (if killed) the killed writer's copy.
        pid_tmps = stale_copies(session)
        allowed = {SESSION, f".{SESSION}.lock"}
        if not _finished(seen.returncode, ref.args):
            allowed.add(temp_copy(session, seen.pid).name)
        assert folder_files(session.parent) <= allowed, (where, folder_files(session.parent))
        after = read_state(session) if session.exists() else None
        try:
            commits = check_transition(
                before, after, command, max_commits=ref.commits, new_per_commit=ref.per_commit,
                min_commits=_min_commits(plan, seen, ref), reference=ref.items or None,
                reference_model=ref.model)
        except AssertionError as exc:
            raise AssertionError(f"{where}: {exc}") from exc
        stats["commits"].append(commits)
        stats["modes"][plan.kind] = stats["modes"].get(plan.kind, 0) + 1
        if pid_tmps:  # a stale copy: readers must still see the committed session only
            stats["stale_tmp"] += 1
            if after is None:
                done = run_here("inspect", SESSION, cwd=session.parent)
                assert done.returncode == 2 and "not found" in done.stderr, where
            else:
                doc = inspect_json(session, session.parent, verify=True)
                assert len(doc["trials"]) == after.n_trials, where
                assert len(doc["assistance"]) == len(after.runs), where
                assert len(doc["audit"]) == len(after.audit), where
        if FULL or pid_tmps or i == n - 1:  # the next command: always when a copy is left
            _check_recovery(ref, session, after)
            stats["recovered"] += 1
    print(f"\nSIGKILL {command}: {n} runs, {stats['killed']} killed mid-run, "
          f"{stats['finished_first']} finished first, all survived with nothing lost; "
          f"commits kept per run {stats['commits']}; stale copies left {stats['stale_tmp']}, "
          f"next command run {stats['recovered']} times and always worked (copies removed); "
          f"moments {stats['modes']}, pace x{pace.factor:.1f} of the reference")


def _finished(code: int | None, args: list) -> bool:
    """The exit code of a command that ran to the end: 0, or 9 for an assist whose runs
    touched a wall (stored all the same; the suites' simulated patients do)."""
    return code == 0 or (code == 9 and "assist" in map(str, args))


def _interrupt_message_ok(stderr: str, first_word: str = "interrupted:") -> bool:
    lines = [ln for ln in stderr.splitlines() if ln.strip() and not ln.startswith("warning:")]
    return len(lines) == 1 and lines[0].startswith(first_word)


def _late_signal_noise(stderr: str) -> bool:
    """Python's note for a KeyboardInterrupt raised where it cannot propagate."""
    return "Exception ignored" in stderr and "KeyboardInterrupt" in stderr


@pytest.mark.slow
@pytest.mark.parametrize("command", COMMANDS)
def test_ctrl_c_at_random_moments_stops_cleanly(command: str, references: dict[str, Reference],
                                               tmp_path: Path) -> None:
    ref = references[command]
    rng = random.Random(f"{RNG_SEED}-int-{command}")
    n = per_command(SIGINTS)
    pace = Pace(ref)
    stats = {"130": 0, "finished": 0, "died_by_sigint": 0, "swallowed": 0, "latency": []}
    session = None
    after = None
    for i in range(n):
        plan = _plan(rng, ref, i, pace, sigint=True)
        base = ref.bases[i % len(ref.bases)]
        session, before = _start(tmp_path / f"{command}-{i:02d}", base)
        seen = watch(ref.args, session.parent, session, plan, signal.SIGINT,
                     exit_timeout=PROMPT_S)
        pace.update(seen)
        where = f"{command} #{i} ({plan.describe()}): rc {signame(seen.returncode)}"
        if seen.signalled:
            stats["latency"].append(seen.exited_at - seen.signalled_at)
        after = read_state(session) if session.exists() else None
        try:
            commits = check_transition(
                before, after, command, max_commits=ref.commits, new_per_commit=ref.per_commit,
                min_commits=_min_commits(plan, seen, ref), reference=ref.items or None,
                reference_model=ref.model)
        except AssertionError as exc:
            raise AssertionError(f"{where}: {exc}") from exc
        finished = commits == ref.commits
        # A clean stop discards the working copy: nothing is left behind.
        assert stale_copies(session) == [], f"{where}: temp copy left after Ctrl-C"
        assert folder_files(session.parent) <= {SESSION, f".{SESSION}.lock"}, where
        if seen.returncode == 130:
            stats["130"] += 1
            assert not has_traceback(seen.stderr), f"{where}:\n{seen.stderr}"
            assert _interrupt_message_ok(seen.stderr), f"{where}: stderr {seen.stderr!r}"
        elif seen.returncode == -signal.SIGINT:
            # rlfd caught it (message printed) but CPython re-raised SIGINT at exit (see the
            # xfail below), or the signal came while Python was exiting after the command.
            stats["died_by_sigint"] += 1
            assert not has_traceback(seen.stderr), f"{where}:\n{seen.stderr}"
            assert finished or _interrupt_message_ok(seen.stderr), f"{where}: {seen.stderr!r}"
        elif _finished(seen.returncode, ref.args):
            assert finished, f"{where} but only {commits} of {ref.commits} commits"
            stats["finished"] += 1
            if has_traceback(seen.stderr):
                # The KeyboardInterrupt was raised inside a weakref callback or a finalizer,
                # where Python prints "Exception ignored" and drops it; the command went on.
                assert _late_signal_noise(seen.stderr), f"{where}:\n{seen.stderr}"
                stats["swallowed"] += 1
        else:
            raise AssertionError(f"{where}:\n{seen.stderr}")
    assert session is not None
    _check_recovery(ref, session, after)
    latency = max(stats["latency"], default=0.0)
    print(f"\nSIGINT {command}: {n} runs, {stats['130']} exited 130 with the message, "
          f"{stats['died_by_sigint']} died by SIGINT (-2), {stats['finished']} had finished "
          f"(exit 0; {stats['swallowed']} with Python's 'Exception ignored' note); session "
          f"intact every time; slowest exit {latency * 1000:.0f} ms after the signal; "
          f"pace x{pace.factor:.1f} of the reference")


@pytest.mark.parametrize(("sig", "code", "first_word"), [
    (signal.SIGINT, 130, "interrupted:"),
    (signal.SIGTERM, 143, "terminated (SIGTERM):"),
    (signal.SIGHUP, 129, "hung up (SIGHUP: the terminal closed):")])
def test_ctrl_c_mid_command_prints_the_message(references: dict[str, Reference],
                                               tmp_path: Path, sig: int, code: int,
                                               first_word: str) -> None:
    """Deterministic: the signal just as the 2nd commit's copy appears, in a 20-trial
    record. SIGTERM and SIGHUP stop it as Ctrl-C does (before, SIGTERM killed it silently
    and left the working copy), with their own word and exit code 128 + the signal."""
    ref = references["record"]
    session, before = _start(tmp_path / "s", ref.bases[1])
    args = record_args(SESSION, 20)
    seen = watch(args, session.parent, session, Plan("appear", k=2), sig,
                 exit_timeout=PROMPT_S)
    assert seen.signalled
    assert seen.returncode in (code, -signal.SIGINT), seen.stderr
    assert not has_traceback(seen.stderr)
    assert _interrupt_message_ok(seen.stderr, first_word), f"stderr was {seen.stderr!r}"
    assert "committed before the interrupt and kept: " in seen.stderr
    assert stale_copies(session) == []
    check_transition(before, read_state(session), "record", max_commits=2, min_commits=1,
                     reference=ref.items)


# -- known bugs, pinned precisely ---------------------------------------------------------
def _python(code: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=cli_env(),
                          capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL)


def test_ctrl_c_while_the_cli_is_built_is_clean(tmp_path: Path) -> None:
    # A SIGINT there raises KeyboardInterrupt inside get_command; raise it there directly.
    code = ("import sys, typer.main\n"
            "def interrupted(*args, **kwargs):\n"
            "    raise KeyboardInterrupt\n"
            "typer.main.get_command = interrupted\n"
            "from rlfd_cli.cli import main\n"
            "main(['inspect', 'S.h5'])\n")
    done = _python(code, tmp_path)
    assert not has_traceback(done.stderr), done.stderr
    assert done.returncode == 130
    assert _interrupt_message_ok(done.stderr), done.stderr


def test_ctrl_c_while_python_exits_is_quiet(tmp_path: Path) -> None:
    # An atexit hook stands for the Ctrl-C landing after main() returned.
    code = ("import atexit, os, signal, sys\n"
            "from rlfd_cli.cli import main\n"
            "atexit.register(lambda: os.kill(os.getpid(), signal.SIGINT) or sum(range(9)))\n"
            "sys.argv = ['rlfd', '--version']\n"
            "main()\n")
    done = _python(code, tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("rlfd ")
    assert not has_traceback(done.stderr), done.stderr
    assert "KeyboardInterrupt" not in done.stderr


EXEC_INTERRUPT = """\
import sys

import rlfd_cli.workflow.recording as recording


def interrupted(*args, **kwargs):
    exec("raise KeyboardInterrupt")  # a Ctrl-C landing inside exec(), as in dataclass set-up


recording.simulate_demonstration = interrupted
from rlfd_cli.cli import main  # noqa: E402

main()
"""


def test_ctrl_c_inside_exec_still_exits_130(tmp_path: Path) -> None:
    (tmp_path / "rlfd_exec_interrupt.py").write_text(EXEC_INTERRUPT)
    done = subprocess.run(
        [sys.executable, "-m", "rlfd_exec_interrupt", *record_args(SESSION, 1)],
        cwd=tmp_path, env=cli_env(), capture_output=True, text=True, timeout=120,
        stdin=subprocess.DEVNULL)
    assert not has_traceback(done.stderr), done.stderr
    assert _interrupt_message_ok(done.stderr), done.stderr
    assert not (tmp_path / SESSION).exists()
    assert done.returncode == 130, f"returncode {signame(done.returncode)}"


SWALLOWED_INTERRUPT = """\
import os
import signal
import weakref

import rlfd_cli.workflow.recording as recording

real = recording.simulate_demonstration


class Thing:
    pass


def swallowed_ctrl_c(_ref):
    os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C lands while a weakref callback runs:
    sum(range(9))  # KeyboardInterrupt is raised here, and Python drops it


def simulate(*args, **kwargs):
    if not hasattr(simulate, "done"):
        simulate.done = True
        thing = Thing()
        ref = weakref.ref(thing, swallowed_ctrl_c)
        del thing
        assert ref() is None
    return real(*args, **kwargs)


recording.simulate_demonstration = simulate
from rlfd_cli.cli import main  # noqa: E402

main()
"""


def test_ctrl_c_landing_in_a_finalizer_still_stops_the_command(
        references: dict[str, Reference], tmp_path: Path) -> None:
    session, before = _start(tmp_path / "s", references["record"].bases[1])
    (session.parent / "rlfd_swallowed_interrupt.py").write_text(SWALLOWED_INTERRUPT)
    done = subprocess.run(
        [sys.executable, "-m", "rlfd_swallowed_interrupt", *record_args(SESSION, 3)],
        cwd=session.parent, env=cli_env(),
        capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    after = read_state(session)
    commits = check_transition(before, after, "record", max_commits=3)
    assert done.returncode in (130, -signal.SIGINT), \
        f"returncode {signame(done.returncode)} after {commits} of 3 commits"
    assert commits < 3
    assert not has_traceback(done.stderr), done.stderr
    assert _interrupt_message_ok(done.stderr), done.stderr


def test_sigkill_during_first_commit_leaves_no_session_but_a_stale_copy(
        tmp_path: Path) -> None:
    """A kill inside the very first commit: no session (a reader says so, it does not read
    the copy), and the next record creates the session from scratch and removes the copy."""
    for attempt in range(8):  # the kill must land before the first rename; retry if late
        folder = tmp_path / f"attempt{attempt}"
        folder.mkdir()
        session = folder / SESSION
        seen = watch(record_args(SESSION, 5), folder, session, Plan("appear", k=1),
                     signal.SIGKILL)
        if seen.returncode == -signal.SIGKILL and not session.exists():
            break
    else:
        pytest.fail("could not kill the writer inside its first commit in 8 attempts")
    assert stale_copies(session) == [temp_copy(session, seen.pid)], folder_files(folder)
    done = run_here("inspect", SESSION, "--json", cwd=folder)
    assert done.returncode == 2 and "session file not found" in done.stderr
    assert not has_traceback(done.stderr)
    run_here_ok(*record_args(SESSION, 1), cwd=folder)
    assert stale_copies(session) == []
    state = read_state(session)
    assert [t.index for t in state.trials["demonstrations"]] == [0]
    assert len(state.audit) == 1

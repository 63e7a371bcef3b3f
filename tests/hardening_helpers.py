"""Helpers for the hardening suites (tests/test_crash_safety.py, tests/test_concurrency.py).

* running ``python -m rlfd_cli`` as a child process and signalling it at chosen moments
  (a time, the k-th appearance of the writer's ``.<name>.<pid>.tmp`` copy, or the k-th
  disappearance of that copy, i.e. just after the k-th commit's rename); :func:`run_here`
  runs it in this process instead, for what needs no real process (the gate suites);
* :func:`read_state`: everything a session visibly holds, read through the public reader,
  with ``verify()`` required clean and every trial, run and model required complete;
* :func:`check_transition`: what a (possibly interrupted) command may have done to a
  session: kept everything committed before it bit for bit, added whole commits only, each
  one matching the uninterrupted reference run, one audit entry per commit.

Everything here only reads sessions; the code under test writes them.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py

from conftest import run_cli
from rlfd_cli.files.naming import trial_stem
from rlfd_cli.files.session import read_session
from rlfd_cli.files.spec import (
    ASSISTANCE,
    OPTIONAL_RUN_UNITS,
    RUN_UNITS,
    SCHEDULE_UNITS,
    TRIAL_GROUPS,
)
from rlfd_cli.files.verification import verify_session

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "profiles" / "paper.yaml"
TASK = ROOT / "sample_data" / "task_two_gaps.yaml"
#: The bundled layout with a 2 s movement and wider gaps (tests/robot_link_task.yaml): for
#: suites whose subject is the commit path, not the task (an assist of it costs half the CPU).
SHORT_TASK = Path(__file__).with_name("robot_link_task.yaml")
SEED = 3  # --seed of every simulated recording in these suites

FULL = os.environ.get("RLFD_FULL") == "1"
POLL_S = 0.0005  # polling period when watching a child (tmp copy, lock file)
DEADLINE_S = 180.0  # generous upper bound for any single child process


def count_from_env(name: str, default: int, full: int) -> int:
    """``$name`` if set, else ``full`` with RLFD_FULL=1, else ``default``."""
    if os.environ.get(name):
        return int(os.environ[name])
    return full if FULL else default


def per_command(total: int, n_commands: int = 3) -> int:
    return max(1, math.ceil(total / n_commands))


# -- running the CLI ---------------------------------------------------------------------------
def cli_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "RLFD_DEBUG"}
    env["MPLBACKEND"] = "Agg"
    return env


def cli(*args: str | os.PathLike) -> list[str]:
    return [sys.executable, "-m", "rlfd_cli", *map(str, args)]


def start(*args: str | os.PathLike, cwd: Path) -> subprocess.Popen:
    """Start ``python -m rlfd_cli ARGS`` (text pipes; outputs here are small)."""
    return subprocess.Popen(cli(*args), cwd=cwd, env=cli_env(), stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def run(*args: str | os.PathLike, cwd: Path,
        timeout: float = DEADLINE_S) -> subprocess.CompletedProcess:
    return subprocess.run(cli(*args), cwd=cwd, env=cli_env(), stdin=subprocess.DEVNULL,
                          capture_output=True, text=True, timeout=timeout)


def run_ok(*args: str | os.PathLike, cwd: Path) -> subprocess.CompletedProcess:
    done = run(*args, cwd=cwd)
    assert done.returncode == 0, (args, done.returncode, done.stderr)
    return done


def run_here(*args: str | os.PathLike, cwd: Path) -> subprocess.CompletedProcess:
    """``rlfd ARGS`` in this process, as a fresh ``python -m rlfd_cli`` would run it
    (conftest.run_cli), for the suites that need no real process: no start-up, no imports,
    the same exit code and output (tests/test_cli_harness.py). No timeout: nothing run this
    way may block (a FIFO input needs :func:`run`)."""
    return run_cli(*args, cwd=cwd)


def run_here_ok(*args: str | os.PathLike, cwd: Path) -> subprocess.CompletedProcess:
    done = run_here(*args, cwd=cwd)
    assert done.returncode == 0, (args, done.returncode, done.stderr)
    return done


def record_args(session: str, trials: int, *, profile: bool = True,
                task: Path = TASK) -> list[str]:
    out = ["record", session]
    if profile:
        out += ["--profile", str(PROFILE)]
    return [*out, "--task", str(task), "--trials", str(trials), "--seed", str(SEED)]


def two_demo_fit(folder: Path) -> Path:
    """``folder/s.h5``: two recorded demonstrations and ``fit --k 2`` (the gate suites' base;
    run in this process)."""
    run_here_ok(*record_args("s.h5", 2), cwd=folder)
    run_here_ok("fit", "s.h5", "--k", "2", cwd=folder)
    return folder / "s.h5"


def children(pid: int) -> set[int]:
    """The pids whose parent is ``pid`` (from /proc)."""
    found = set()
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                stat = Path(f"/proc/{name}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.add(int(name))
    return found


def alive(pid: int) -> bool:
    """Whether ``pid`` exists and is not a zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def temp_copy(session: Path, pid: int) -> Path:
    """The writer's working copy (session_store.SessionWriter.change)."""
    return session.with_name(f".{session.name}.{pid}.tmp")


def lock_file(session: Path) -> Path:
    return session.with_name(f".{session.name}.lock")


def holds_lock(session: Path, pid: int) -> bool:
    """True once ``pid`` has taken the write lock (it writes ``pid <pid>: ...`` into it)."""
    try:
        return lock_file(session).read_text(errors="replace").startswith(f"pid {pid}:")
    except OSError:
        return False


def has_traceback(text: str) -> bool:
    return "Traceback (most recent call last)" in text


def copy_session(src: Path | None, dst: Path) -> None:
    if src is not None:
        shutil.copyfile(src, dst)


# -- signalling a child at a chosen moment ---------------------------------------------------
@dataclass(frozen=True)
class Plan:
    """When to signal: ``at`` seconds after start (``after_lock``: after it took the lock),
    or right after the ``k``-th appearance (+ ``delay``) / disappearance of its tmp copy."""

    kind: str  # "time" | "appear" | "gone" | "never"
    at: float = 0.0
    k: int = 1
    delay: float = 0.0
    after_lock: bool = False

    def describe(self) -> str:
        if self.kind == "time":
            return f"t={'lock+' if self.after_lock else ''}{self.at:.3f}s"
        if self.kind == "appear":
            return f"tmp#{self.k} appears +{self.delay * 1000:.1f}ms"
        if self.kind == "gone":
            return f"tmp#{self.k} renamed"
        return "never"


@dataclass
class Watch:
    """What was seen of one child: its timings and the life of its tmp copies."""

    started: float
    pid: int = 0
    signalled_at: float | None = None
    lock_at: float | None = None
    exited_at: float | None = None
    appear: list[float] = field(default_factory=list)
    gone: list[float] = field(default_factory=list)
    returncode: int | None = None
    stdout: str = ""
    stderr: str = ""

    @property
    def duration(self) -> float:
        assert self.exited_at is not None
        return self.exited_at - self.started

    @property
    def tmp_lifetimes(self) -> list[float]:
        return [b - a for a, b in zip(self.appear, self.gone, strict=False)]

    @property
    def signalled(self) -> bool:
        return self.signalled_at is not None


def watch(args: list[str], cwd: Path, session: Path, plan: Plan,
          sig: int = signal.SIGKILL, *, exit_timeout: float = DEADLINE_S) -> Watch:
    """Run the CLI with ``args``; signal it as ``plan`` says (unless it exits first)."""
    started = time.monotonic()
    proc = start(*args, cwd=cwd)
    seen = Watch(started, proc.pid)
    tmp = temp_copy(session, proc.pid)
    present = False
    fire_at: float | None = None
    if plan.kind == "time" and not plan.after_lock:
        fire_at = started + plan.at
    try:
        while proc.poll() is None:
            now = time.monotonic()
            if now - started > DEADLINE_S:
                raise AssertionError(f"{args} still running after {DEADLINE_S} s")
            if seen.lock_at is None and holds_lock(session, proc.pid):
                seen.lock_at = now
                if plan.kind == "time" and plan.after_lock:
                    fire_at = now + plan.at
            exists = os.path.exists(tmp)
            if exists and not present:
                seen.appear.append(now)
                if plan.kind == "appear" and len(seen.appear) == plan.k:
                    fire_at = now + plan.delay
            elif present and not exists:
                seen.gone.append(now)
                if plan.kind == "gone" and len(seen.gone) == plan.k:
                    fire_at = now
            present = exists
            if fire_at is not None and seen.signalled_at is None and now >= fire_at:
                proc.send_signal(sig)
                seen.signalled_at = time.monotonic()
                break
            time.sleep(POLL_S)
        try:
            seen.stdout, seen.stderr = proc.communicate(timeout=exit_timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            raise AssertionError(f"{args}: did not exit within {exit_timeout} s of "
                                 f"signal {sig}") from None
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    seen.exited_at = time.monotonic()
    seen.returncode = proc.returncode
    # The child is gone: a tmp copy it left (killed) can only be stale now.
    if seen.signalled and present and not os.path.exists(tmp):
        seen.gone.append(seen.exited_at)
    return seen


# -- what a session visibly holds ----------------------------------------------------------
@dataclass
class Item:
    """A trial, run or model: its run index (or fit id) and its datasets' sha256."""

    name: str
    index: int
    data: dict[str, str]  # dataset path relative to the item -> sha256


@dataclass
class State:
    datasets: dict[str, str]  # every dataset but /audit: path (no leading /) -> sha256
    trials: dict[str, list[Item]]  # kind -> trials in order
    runs: list[Item]
    model: Item | None
    history: dict[str, Item]
    audit: list[str]  # raw audit lines
    entries: list[dict[str, Any]]

    @property
    def n_trials(self) -> int:
        return sum(len(v) for v in self.trials.values())

    def counts(self) -> tuple[int, int, int, int]:
        return (self.n_trials, len(self.runs), len(self.history) + (self.model is not None),
                len(self.audit))


def _datasets(group: h5py.Group) -> dict[str, str]:
    out: dict[str, str] = {}

    def visit(name: str, item: Any) -> None:
        if isinstance(item, h5py.Dataset) and name != "audit":
            sha = item.attrs.get("sha256")
            out[name] = sha.decode() if isinstance(sha, bytes) else str(sha)

    group.visititems(visit)
    return out


def _only_numbered(group: h5py.Group | None, stem: str) -> None:
    if group is None:
        return
    for name in group:
        assert re.fullmatch(rf"{stem}_\d{{3,}}", name), f"unexpected member {group.name}/{name}"


def _model_item(reader: Any, where: str) -> Item:
    reader.model(where)  # full read: checksums, shapes, K agreement, profile text
    group = reader.h5[where]
    assert set(group) >= {"gmm", "schedule", "profile"}, f"/{where} incomplete: {set(group)}"
    assert set(group["gmm"]) == {"weights", "means", "covariances"}, \
        f"/{where}/gmm incomplete: {set(group['gmm'])}"
    assert set(group["schedule"]) == set(SCHEDULE_UNITS), \
        f"/{where}/schedule incomplete: {set(group['schedule'])}"
    assert "yaml" in group["profile"], f"/{where}/profile has no yaml"
    fit_id = str(group.attrs["fit_id"])
    return Item(fit_id, int(fit_id.rsplit("_", 1)[1]), _datasets(group))


def read_state(path: Path) -> State:
    """Open ``path`` with the public reader and return what it holds.

    Fails (AssertionError) unless verify() is clean and nothing is partial: every trial has
    t/position(/force) of one length, every run its 8 datasets, every model gmm + schedule.
    """
    with read_session(path) as reader:
        problems = verify_session(reader)
        assert problems == [], f"verify() of {path.name}: {problems}"
        assert reader.datasets_checked > 0
        h5 = reader.h5
        trials: dict[str, list[Item]] = {}
        for kind in TRIAL_GROUPS:
            _only_numbered(h5.get(kind), trial_stem(h5, kind))
            items = []
            for name in reader.trial_names(kind):
                record = reader.trial(name, kind)
                group = h5[f"{kind}/{name}"]
                expected = {"t", "position"} | ({"force"} if record.force is not None else set())
                simulated = str(record.attrs.get("source", "")).startswith("simulator")
                if simulated:  # a simulated trial stores the layout it was made on
                    expected |= {"task_yaml"}
                assert set(group) == expected, f"/{kind}/{name} incomplete: {set(group)}"
                if simulated:
                    assert record.force is not None, f"/{kind}/{name} has no force"
                items.append(Item(name, int(record.attrs["run_index"]), _datasets(group)))
            trials[kind] = items
        _only_numbered(h5.get(ASSISTANCE), "run")
        runs = []
        for name in reader.run_names():
            record = reader.run(name)  # every dataset read and checksum-verified
            group = h5[f"{ASSISTANCE}/{name}"]
            assert set(RUN_UNITS) <= set(group) <= set(RUN_UNITS) | set(OPTIONAL_RUN_UNITS), \
                f"/{ASSISTANCE}/{name} incomplete: {set(group)}"
            n = {a.shape[0] for a in record.arrays.values()}
            assert len(n) == 1, f"/{ASSISTANCE}/{name}: datasets of different lengths {n}"
            runs.append(Item(name, int(record.attrs["run_index"]), _datasets(group)))
        model = _model_item(reader, "model") if reader.has_model() else None
        _only_numbered(h5.get("model_history"), "fit")
        history = {}
        for where in reader.model_history():
            item = _model_item(reader, where)
            assert where.endswith(item.name), f"/{where} holds {item.name}"
            history[item.name] = item
        entries = reader.audit()
        audit = [x.decode() if isinstance(x, bytes) else str(x) for x in h5["audit"][()]] \
            if "audit" in h5 else []
        state = State(_datasets(h5), trials, runs, model, history, audit, entries)
    check_audit_matches_contents(state)
    return state


_RECORD_RUN = re.compile(r"\(seed (\d+), run (\d+)\)")


def check_audit_matches_contents(state: State) -> None:
    """One audit entry per visible commit: a record entry per trial (in order), a fit entry
    per model (current and history), an assist entry per batch of runs (labels in order)."""
    by_action: dict[str, list[dict[str, Any]]] = {}
    for entry in state.entries:
        by_action.setdefault(entry["action"], []).append(entry)
    assert set(by_action) <= {"record", "fit", "assist"}, f"actions {set(by_action)}"
    records = by_action.get("record", [])
    all_trials = [t for kind in TRIAL_GROUPS for t in state.trials.get(kind, [])]
    assert len(records) == len(all_trials), \
        f"{len(records)} record audit entries for {len(all_trials)} trials"
    for kind in TRIAL_GROUPS:
        kind_records = [e for e in records
                        if ("patient-alone" in e["summary"]) == (kind == "unassisted")]
        indices = [int(_RECORD_RUN.search(e["summary"])[2]) for e in kind_records]
        assert indices == [t.index for t in state.trials.get(kind, [])], \
            f"{kind}: audit runs {indices} vs trials {[t.index for t in state.trials[kind]]}"
    fits = by_action.get("fit", [])
    assert len(fits) == len(state.history) + (state.model is not None), \
        f"{len(fits)} fit audit entries for {len(state.history)} + current model(s)"
    labels = [label for e in by_action.get("assist", []) for label in e["details"]["runs"]]
    assert len(labels) == len(state.runs), f"{len(labels)} audited runs, {len(state.runs)} stored"
    for label, run_item in zip(labels, state.runs, strict=True):
        assert label.endswith(f" run {run_item.index}"), (label, run_item.name)


# -- what a command may have done ------------------------------------------------------------
def by_index(items: list[Item]) -> dict[int, dict[str, str]]:
    return {item.index: item.data for item in items}


def check_transition(before: State | None, after: State | None, command: str, *,
                     max_commits: int, new_per_commit: int = 1,
                     reference: dict[int, dict[str, str]] | None = None,
                     reference_model: dict[str, str] | None = None,
                     min_commits: int = 0, per_command: int | None = None) -> int:
    """Check ``after`` is ``before`` plus 0..max_commits whole commits of ``command``
    (``per_command``: the trials each of several commands recorded; None: one command).

    Everything in ``before`` is still there with the same checksums (a refitted model moved
    to /model_history); new trials/runs continue the numbering, carry their index within
    the command and equal the uninterrupted reference run's item of the same run index
    (when ``reference`` has it); a new model equals ``reference_model``; nothing else
    appeared; one audit entry per commit. Returns
    the number of commits made.
    """
    if after is None:
        assert before is None, "the session disappeared"
        assert min_commits == 0, "a commit was seen but the session does not exist"
        return 0
    before_audit = before.audit if before else []
    assert after.audit[:len(before_audit)] == before_audit, "audit log was not appended to"
    commits = len(after.audit) - len(before_audit)
    assert min_commits <= commits <= max_commits, \
        f"{commits} commit(s); expected {min_commits}..{max_commits}"
    new_entries = after.entries[len(before_audit):]
    assert all(e["action"] == command for e in new_entries), [e["action"] for e in new_entries]

    moved = ""
    if command == "fit" and commits and before and before.model:
        moved = f"model_history/{before.model.name}"
    expected_new: set[str] = set()
    kept = {}
    for path, sha in (before.datasets if before else {}).items():
        if moved and path.startswith("model/"):
            path = f"{moved}/{path[len('model/'):]}"
        kept[path] = sha
    for path, sha in kept.items():
        assert after.datasets.get(path) == sha, f"/{path} changed or vanished"
    if before is None:
        expected_new |= {"profile/yaml", "task/yaml"}

    if command == "record":
        old = before.trials["demonstrations"] if before else []
        new = after.trials["demonstrations"]
        assert [t.name for t in new[:len(old)]] == [t.name for t in old]
        added = new[len(old):]
        assert len(added) == commits * new_per_commit, (len(added), commits)
        for j, trial in enumerate(added):
            # index within its command (commands of ``per_command`` trials each start at 0)
            expected = j if per_command is None else j % per_command
            assert trial.index == expected, (trial.name, trial.index)
            if reference is not None and trial.index in reference:
                assert trial.data == reference[trial.index], f"{trial.name} differs from ref"
            expected_new |= {f"demonstrations/{trial.name}/{p}" for p in trial.data}
    else:
        assert after.trials == (before.trials if before else {}), "trials changed"

    if command == "assist":
        old_runs = before.runs if before else []
        assert [r.name for r in after.runs[:len(old_runs)]] == [r.name for r in old_runs]
        added = after.runs[len(old_runs):]
        assert len(added) in {commits * new_per_commit}, \
            f"{len(added)} new runs for {commits} commit(s): partial batch"
        for j, run_item in enumerate(added):
            assert run_item.index == j, (run_item.name, run_item.index)  # within the command
            if reference is not None and run_item.index in reference:
                assert run_item.data == reference[run_item.index], f"{run_item.name} != ref"
            expected_new |= {f"{ASSISTANCE}/{run_item.name}/{p}" for p in run_item.data}
    else:
        assert [r.name for r in after.runs] == [r.name for r in (before.runs if before else [])]

    if command == "fit" and commits:
        assert after.model is not None
        if reference_model is not None:
            assert after.model.data == reference_model, "new model differs from reference"
        expected_new |= {f"model/{p}" for p in after.model.data}
        old_history = dict(before.history) if before else {}
        if before and before.model:
            old_history[before.model.name] = before.model
        assert {k: v.data for k, v in after.history.items()} == \
            {k: v.data for k, v in old_history.items()}, "model history changed"
    else:
        assert (after.model.data if after.model else None) == \
            (before.model.data if before and before.model else None), "model changed"

    unexpected = set(after.datasets) - set(kept) - expected_new
    assert not unexpected, f"datasets from no visible commit: {sorted(unexpected)[:5]}"
    return commits


def inspect_json(session: Path, cwd: Path, *, verify: bool = False) -> dict[str, Any]:
    """``rlfd inspect SESSION --json [--verify]``: must succeed with one JSON document."""
    args = ["inspect", session.name, "--json"] + (["--verify"] if verify else [])
    done = run_here(*args, cwd=cwd)
    assert done.returncode == 0, (done.returncode, done.stderr)
    assert not has_traceback(done.stderr), done.stderr
    return json.loads(done.stdout)


def folder_files(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


def stale_copies(session: Path) -> list[Path]:
    return sorted(p for p in session.parent.iterdir()
                  if re.fullmatch(re.escape(f".{session.name}.") + r"\d+\.tmp", p.name))


def wait_until(predicate: Any, what: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(POLL_S * 4)


def signame(rc: int | None) -> str:
    if rc is not None and rc < 0:
        return signal.Signals(-rc).name
    return str(rc)

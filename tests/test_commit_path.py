"""The commit path (rlfd_cli.files.session_store): the session is copied by the kernel, HDF5
appends to the copy, the copy is renamed over the session.

* A SIGKILL inside the new windows (during the kernel copy, during HDF5's append to the copy)
  leaves the old session byte for byte, verifying; the next writer removes the copy.
* A failed write (a full disk) is never shown to HDF5: the change fails with a clean storage
  error, the session is unchanged, no copy is left, and the next change in the same process
  works.
* A commit appends: objects already committed keep their place in the file, and only what the
  change touched is resealed.
* `rlfd inspect S --plot S` (the output folder is the session): exit 2.
* `assist` refuses (exit 5) before running when the disk cannot hold the commit.
* Forked batch workers never write through the parent's progress-bar redirection.
"""

from __future__ import annotations

import errno
import hashlib
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import make_demos, run_cli, write_demo_csvs, write_profile
from rlfd_cli.errors import StorageError
from rlfd_cli.files import session_store
from rlfd_cli.files.profile import load_profile
from rlfd_cli.files.sealing import object_addresses
from rlfd_cli.files.session import read_session
from rlfd_cli.files.session_store import SessionWriter
from rlfd_cli.files.verification import verify_session
from rlfd_cli.files.writer import add_run, add_trial
from rlfd_cli.workflow.importing import import_csv_trials

ARGV = ["rlfd", "test"]
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def session(tmp_path: Path) -> Path:
    """A session with two imported demonstrations and one stored run."""
    profile = load_profile(write_profile(tmp_path / "profile.yaml"))
    csvs = write_demo_csvs(tmp_path / "csv", make_demos(2, duration=2.0))
    path = tmp_path / "s.h5"
    import_csv_trials(path, csvs, profile, ["rlfd", "record", str(path)])
    with SessionWriter(path, ARGV) as w, w.change("assist", "one run") as h5:
        add_run(h5, _run_arrays(3000), _RUN_ATTRS)
    return path


_RUN_ATTRS = {"mode": "patient", "success": True, "run_index": 0, "stop_reason": "none",
              "fit_id": "fit_001"}


def _run_arrays(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(n)
    arrays = {k: rng.normal(size=(n, 2)) for k in ("position", "command", "target", "force",
                                                    "deviation")}
    arrays.update(t=np.arange(n) * 1e-3, k_t=rng.uniform(1, 1800, n),
                  k_n=rng.uniform(1, 1800, n))
    return arrays


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _copies(path: Path) -> list[str]:
    return sorted(p.name for p in path.parent.glob(f".{path.name}.*.tmp"))


def _verifies(path: Path) -> None:
    with read_session(path) as reader:
        assert verify_session(reader) == []


KILLED_WRITER = """\
import os, signal, sys
import numpy as np
from rlfd_cli.files import kernel_copy
from rlfd_cli.files.session_store import SessionWriter
from rlfd_cli.files.writer import add_run

where = sys.argv[2]
if where == "copy":  # the kernel copy has done part of the file
    def part(src, dst, left):
        os.copy_file_range(src, dst, max(1, left // 2))
        os.kill(os.getpid(), signal.SIGKILL)
    kernel_copy._copy_range = part
n = 3000
arrays = {k: np.ones((n, 2)) for k in ("position", "command", "target", "force", "deviation")}
arrays.update(t=np.arange(n) * 1e-3, k_t=np.ones(n), k_n=np.ones(n))
attrs = {"mode": "patient", "success": True, "run_index": 1, "stop_reason": "none",
         "fit_id": "fit_001"}
with SessionWriter(sys.argv[1], ["killed"]) as w, w.change("assist", "killed") as h5:
    add_run(h5, arrays, attrs)
    h5.flush()  # the new run's data and metadata are in the copy
    os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.mark.parametrize("where", ["copy", "append"])
def test_sigkill_in_the_copy_or_the_append_leaves_the_old_session(session: Path,
                                                                  where: str) -> None:
    before = _digest(session)
    done = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(session), where],
                          capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL)
    assert done.returncode == -signal.SIGKILL, done.stderr
    assert _digest(session) == before  # the session itself was never opened for writing
    assert len(_copies(session)) == 1  # the killed writer's copy, which no reader opens
    _verifies(session)
    with SessionWriter(session, ARGV) as w:  # the next writer removes it
        assert _copies(session) == []
        with w.change("record", "after the kill") as h5:
            add_trial(h5, "demonstrations", np.arange(20) / 50, np.zeros((20, 2)), None, {})
    _verifies(session)
    with read_session(session) as reader:
        assert reader.run_names() == ["run_001"]
        assert [e["action"] for e in reader.audit()][-2:] == ["assist", "record"]


@pytest.mark.parametrize("fail", [errno.ENOSPC, errno.EFBIG])
def test_a_failed_write_is_a_clean_error_and_the_session_is_unchanged(
        session: Path, monkeypatch: pytest.MonkeyPatch, fail: int) -> None:
    before = _digest(session)
    real = session_store.os.pwrite
    calls = {"n": 0}

    def pwrite(fd: int, data: bytes, offset: int) -> int:
        calls["n"] += 1
        if calls["n"] > 3:  # the first writes go through; then the disk is full
            raise OSError(fail, "no room")
        return real(fd, data, offset)

    monkeypatch.setattr(session_store.os, "pwrite", pwrite)
    with SessionWriter(session, ARGV) as w:
        with pytest.raises(StorageError, match=r"disk full.*unchanged"), \
                w.change("assist", "doomed") as h5:
            add_run(h5, _run_arrays(5000), {**_RUN_ATTRS, "run_index": 1})
        assert _digest(session) == before and _copies(session) == []
        monkeypatch.setattr(session_store.os, "pwrite", real)  # space again
        with w.change("assist", "fits now") as h5:
            add_run(h5, _run_arrays(5000), {**_RUN_ATTRS, "run_index": 1})
    _verifies(session)
    with read_session(session) as reader:
        assert reader.run_names() == ["run_001", "run_002"]


def test_a_commit_appends_and_reseals_only_what_it_touched(
        session: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import h5py

    with h5py.File(session, "r") as h5:
        old = object_addresses(h5)
    written = []
    real = session_store.seal_changed

    def counting(h5: h5py.File, before: dict[str, int] | None = None,
                 original: Path | None = None, **kw: dict[str, int]) -> int:
        written.append(real(h5, before, original, **kw))
        return written[-1]

    monkeypatch.setattr(session_store, "seal_changed", counting)
    with SessionWriter(session, ARGV) as w, w.change("assist", "another") as h5:
        add_run(h5, _run_arrays(3000), {**_RUN_ATTRS, "run_index": 1})
    with h5py.File(session, "r") as h5:
        new = object_addresses(h5)
    assert {name: new[name] for name in old} == old  # nothing committed moved
    added = set(new) - set(old)
    assert added == {"assistance/run_002", *(f"assistance/run_002/{k}" for k in
                                             _run_arrays(2))}
    # the new group and its 8 datasets, /assistance (its counter), /audit and the root
    assert written == [len(added) + 3]
    _verifies(session)


def test_inspect_plot_into_the_session_itself_is_refused(session: Path) -> None:
    """``rlfd inspect s.h5 --plot s.h5`` (or a link to it): bad input, exit 2, untouched."""
    before = _digest(session)
    link = session.with_name("link.h5")
    link.symlink_to(session.name)
    for target in (session, link):
        done = run_cli("inspect", session, "--plot", target)
        assert done.returncode == 2, done.stderr
        assert "same file as the input" in done.stderr and "Traceback" not in done.stderr
    assert _digest(session) == before


def test_assist_refuses_before_running_when_the_disk_cannot_hold_the_commit(
        session: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The commit needs room for a working copy of the session plus the new runs."""
    import shutil

    from rlfd_cli.workflow import assisting

    size = session.stat().st_size
    need = size + 10 * 12_000 * assisting.DISK_BYTES_PER_TICK
    usage = shutil.disk_usage(session.parent)
    monkeypatch.setattr(assisting.shutil, "disk_usage",
                        lambda _: usage._replace(free=need - 1))
    with pytest.raises(StorageError, match=r"not enough disk space.*nothing was run"):
        assisting.check_disk(session, 12_000, 10)
    monkeypatch.setattr(assisting.shutil, "disk_usage", lambda _: usage._replace(free=need))
    assisting.check_disk(session, 12_000, 10)


HELD_STDERR = """\
import io
import sys
import threading

from rlfd_cli.workflow.batch_pool import run_jobs

held = threading.Lock()


class Redirected(io.TextIOBase):  # sys.stderr as a progress bar redirects it: its writes
    # take a lock the bar's refresh thread holds while it draws

    def write(self, text):
        with held:
            return sys.__stderr__.write(text)


ready = threading.Event()


def drawing():
    held.acquire()  # caught mid-draw by the fork: the lock stays held in the child
    ready.set()
    threading.Event().wait()


threading.Thread(target=drawing, daemon=True).start()
ready.wait()
sys.stderr = Redirected()


def job(i):
    sys.stderr.write(f"warning: job {i}\\n")  # a worker's warning
    return i


print(run_jobs(job, [(1,), (2,), (3,)], 2))
"""


def test_forked_batch_workers_do_not_inherit_a_held_stderr_lock(tmp_path: Path) -> None:
    """A batch worker forked while the progress bar's thread held its stderr redirection's
    lock (measured with rich: 1 fork in 200 at 50 Hz) blocked on its first warning, and the
    batch with it; here the lock is held for the whole batch, so the old code always hung."""
    try:
        done = subprocess.run([sys.executable, "-c", HELD_STDERR], cwd=tmp_path,
                              capture_output=True, text=True, timeout=60,
                              stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        pytest.fail("the batch hung: a worker blocked on the inherited stderr lock")
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[1, 2, 3]"
    assert sorted(done.stderr.splitlines()) == [f"warning: job {i}" for i in (1, 2, 3)]


def test_a_record_that_fails_part_way_names_the_trials_it_kept(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The disk fills after the first of three simulated trials is committed: exit 5, and the
    one line says that trial is kept (it used to say "the session is unchanged", so a
    therapist would record again and store the trial twice); the session verifies."""
    real_write, real_rename = session_store.os.pwrite, session_store._rename_into_place
    committed: list[str] = []

    def rename(temp: Path, path: Path, what: str) -> None:
        real_rename(temp, path, what)
        committed.append(what)

    def pwrite(fd: int, data: bytes, offset: int) -> int:
        if committed:  # after the first commit the disk is full
            raise OSError(errno.ENOSPC, "no room")
        return real_write(fd, data, offset)

    monkeypatch.setattr(session_store, "_rename_into_place", rename)
    monkeypatch.setattr(session_store.os, "pwrite", pwrite)
    session = tmp_path / "s.h5"
    done = run_cli("record", session, "--profile", ROOT / "profiles" / "paper.yaml", "--task",
                   ROOT / "sample_data" / "task_two_gaps.yaml", "--trials", "3", "--seed", "4")
    monkeypatch.setattr(session_store.os, "pwrite", real_write)
    assert done.returncode == 5, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert "disk full" in done.stderr and "unchanged" not in done.stderr
    assert "the trials kept: demo_001 (1 of 3)" in done.stderr
    _verifies(session)
    with read_session(session) as reader:
        assert reader.trial_names() == ["demo_001"]

"""A commit costs what it adds (rlfd_cli.files.verified_mark, files.session_store).

* After a full check or a commit, the lock file marks the file state; the next writer on that
  very state checks what a commit extends, not every stored run, and a file changed in any
  other way is checked in full again.
* The mark cannot see damage the disk does later (simulated here: the bytes are damaged,
  then the mark is rewritten to the damaged state). Such damage is never acted on (what a
  command reads is checked as it is read), never resealed (an object a commit reseals is
  checked in the original first) and still named by ``inspect --verify``.
* What a commit adds is read back with the readers' checks before it is committed.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import VALID_PROFILE, flip_byte, run_cli
from rlfd_cli import __version__
from rlfd_cli.errors import IntegrityError
from rlfd_cli.files import verified_mark
from rlfd_cli.files.sealing import seal_all
from rlfd_cli.files.session_store import SessionWriter
from rlfd_cli.files.writer import add_run

SHORT_TASK = Path(__file__).parent / "corpus" / "sessions" / "v1_task.yaml"


def ok(*args: str | Path) -> str:
    done = run_cli(*args)
    # assist exits 9 when a run touched a wall (the runs are stored)
    assert done.returncode in ((0, 9) if str(args[0]) == "assist" else (0,)), done.stderr
    return done.stdout


def lock_of(session: Path) -> Path:
    return session.with_name(f".{session.name}.lock")


def stored_mark(session: Path) -> dict | None:
    fd = os.open(lock_of(session), os.O_RDONLY)
    try:
        return verified_mark.read_mark(fd)
    finally:
        os.close(fd)


def current_mark(session: Path) -> dict | None:
    """The mark of the session file as it is now (what a writer compares)."""
    with h5py.File(session, "r") as h5:
        entries, head = h5.attrs["audit_entries"], h5.attrs["audit_head_sha256"]
    fd = os.open(session, os.O_RDONLY)
    try:
        return verified_mark.make_mark(verified_mark.file_state(fd), entries, head)
    finally:
        os.close(fd)


def remark(session: Path) -> None:
    """Mark the session's present state as checked: what the lock file says after damage
    the disk did on its own (which changes no timestamp)."""
    fd = os.open(lock_of(session), os.O_RDWR)
    try:
        verified_mark.write_lock_text(fd, "pid 0: test", current_mark(session))
    finally:
        os.close(fd)


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def raw_chunk(session: Path, dataset: str) -> bytes:
    with h5py.File(session, "r") as h5:
        info = h5[dataset].id.get_chunk_info(0)
    with session.open("rb") as handle:
        handle.seek(info.byte_offset)
        return handle.read(info.size)


@pytest.fixture(scope="module")
def assisted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3 simulated demonstrations, a model, 2 assisted runs; every commit made by rlfd."""
    folder = tmp_path_factory.mktemp("marked")
    (folder / "p.yaml").write_text(VALID_PROFILE, encoding="utf-8")
    session = folder / "s.h5"
    ok("record", session, "--profile", folder / "p.yaml", "--task", SHORT_TASK, "--trials",
       "3", "--seed", "1")
    ok("fit", session, "--k", "3")
    ok("assist", "--unchecked", session, "--trials", "2", "--seed", "2")
    return session


@pytest.fixture
def session(assisted: Path, tmp_path: Path) -> Path:
    """A copy of ``assisted`` with one commit made on it here, so its lock file marks it."""
    copy = tmp_path / "s.h5"
    copy.write_bytes(assisted.read_bytes())
    ok("assist", "--unchecked", copy, "--trials", "1", "--seed", "3")
    return copy


def test_every_commit_marks_the_state_it_made(session: Path) -> None:
    mark = stored_mark(session)
    assert mark is not None and mark == current_mark(session)
    with h5py.File(session, "r") as h5:
        entries = h5["audit"].shape[0]
    assert mark["rlfd_version"] == __version__ and mark["audit_entries"] == entries
    text = lock_of(session).read_text(encoding="utf-8")
    assert text.splitlines()[0].startswith("pid ") and "assist" in text.splitlines()[0]
    with SessionWriter(session, ["test"]) as writer:
        writer.verify_once()
        assert writer.checked == "marked"


def test_a_file_changed_in_any_other_way_is_checked_in_full(session: Path) -> None:
    stat = session.stat()
    os.utime(session, ns=(stat.st_atime_ns, stat.st_mtime_ns))  # same mtime, new ctime
    with SessionWriter(session, ["test"]) as writer:
        writer.verify_once()
        assert writer.checked == "full"
    assert stored_mark(session) == current_mark(session)  # the full check marked it again
    with SessionWriter(session, ["test"]) as writer:
        writer.verify_once()
        assert writer.checked == "marked"


def test_another_tool_s_valid_but_inconsistent_edit_is_refused_by_every_writer(
        session: Path) -> None:
    # Sealed again, so only the full check's rules (here the run attribute schema) see it.
    with h5py.File(session, "r+") as h5:
        h5["assistance/run_001"].attrs["collisions"] = "many"
        seal_all(h5)
    before = sha(session)
    done = run_cli("assist", "--unchecked", session, "--trials", "1")
    assert done.returncode == 4, done.stderr
    assert "/assistance/run_001" in done.stderr and "collisions" in done.stderr
    assert sha(session) == before


def test_disk_damage_in_a_run_no_command_reads_is_kept_for_verify_to_name(
        session: Path) -> None:
    flip_byte(session, "assistance/run_001/position")
    damaged = raw_chunk(session, "assistance/run_001/position")
    remark(session)
    done = run_cli("assist", "--unchecked", session, "--trials", "1", "--seed", "4")
    assert done.returncode in (0, 9), done.stderr  # the new run is stored (9: it hit a wall)
    with h5py.File(session, "r") as h5:
        assert "run_004" in h5["assistance"]
    assert raw_chunk(session, "assistance/run_001/position") == damaged  # not rewritten
    verify = run_cli("inspect", session, "--verify")
    assert verify.returncode == 4
    assert "/assistance/run_001/position" in verify.stderr + verify.stdout
    assert "run_004" not in verify.stderr + verify.stdout


def test_disk_damage_in_what_a_command_reads_still_stops_it(session: Path) -> None:
    flip_byte(session, "model/schedule/k_t")
    remark(session)
    before = sha(session)
    done = run_cli("assist", "--unchecked", session, "--trials", "1")
    assert done.returncode == 4, done.stderr
    assert "/model/schedule/k_t" in done.stderr
    assert sha(session) == before


@pytest.mark.parametrize(("item", "command"), [
    # a counter advances: checked up front
    ("assistance", ["assist", "--unchecked", "--trials", "1"]),
    ("model/gmm", ["fit", "--k", "2"]),  # moved to /model_history: checked before resealed
])
def test_disk_damage_in_an_object_a_commit_reseals_is_refused_not_resealed(
        session: Path, item: str, command: list[str]) -> None:
    with h5py.File(session, "r+") as h5:  # an attribute changes without its seal
        h5[item].attrs["note"] = "damaged"
    remark(session)
    before = sha(session)
    done = run_cli(command[0], session, *command[1:])
    assert done.returncode == 4, done.stderr
    assert f"/{item}" in done.stderr and "Traceback" not in done.stderr
    assert sha(session) == before


def test_a_change_readers_would_refuse_is_not_committed(session: Path) -> None:
    n = 50
    arrays = {k: np.zeros((n, 2)) for k in ("position", "command", "target", "force",
                                            "deviation")}
    arrays.update(t=np.arange(n)[::-1] * 1e-3, k_t=np.ones(n), k_n=np.ones(n))  # time reversed
    attrs = {"mode": "patient", "success": True, "run_index": 3, "stop_reason": "none",
             "fit_id": "fit_001"}
    before = sha(session)
    with SessionWriter(session, ["test"]) as writer, pytest.raises(
            IntegrityError, match=r"does not read back.*not strictly increasing"), \
            writer.change("assist", "reversed") as h5:
        add_run(h5, arrays, attrs)
    assert sha(session) == before
    assert stored_mark(session) == current_mark(session)  # still the state it was


def test_a_mark_is_for_one_version_and_fine_timestamps_only() -> None:
    state = [1, 2, 3, 4, 1_700_000_000_123_456_789]
    mark = verified_mark.make_mark(state, 5, b"ab")
    assert mark == {"state": state, "audit_entries": 5, "audit_head_sha256": "ab",
                    "rlfd_version": __version__}
    assert verified_mark.matches(mark, dict(mark))
    assert not verified_mark.matches(mark, {**mark, "rlfd_version": "0.0.1"})
    assert not verified_mark.matches(mark, {**mark, "state": [1, 2, 3, 4, state[4] + 1]})
    assert not verified_mark.matches(None, mark)
    assert verified_mark.make_mark([1, 2, 3, 4, 1_700_000_000 * 10**9], 5, "ab") is None


def test_a_commit_never_reseals_an_object_damaged_before_it(tmp_path: Path) -> None:
    from rlfd_cli.files.sealing import object_addresses, seal_changed

    for damaged in (True, False):
        original = tmp_path / f"original_{damaged}.h5"
        with h5py.File(original, "w") as h5:
            h5.create_group("layouts/layout_1")
            seal_all(h5)
            if damaged:  # an attribute changed later, without its seal
                h5["layouts/layout_1"].attrs["k_max"] = 1e9
        copy = tmp_path / f"copy_{damaged}.h5"
        copy.write_bytes(original.read_bytes())
        with h5py.File(copy, "r+") as h5:
            before = object_addresses(h5)
            h5.create_group("layouts/layout_1/schedule")  # its parent's counter advances
            h5["layouts/layout_1"].attrs["last"] = 1
            if damaged:
                with pytest.raises(IntegrityError, match="attributes of /layouts/layout_1"):
                    seal_changed(h5, before, original)
            else:
                assert seal_changed(h5, before, original) == 2  # the new group, layout_1

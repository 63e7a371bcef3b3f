"""Issue 19, class "the verified mark skips what stops hangs": a mark is only a cache.

The earlier suite (tests/test_verified_mark.py) showed that a mark matches only the state rlfd
checked, assuming the file's times are honest and the lock file is rlfd's own. Here the
mark is made to match a changed file in the ways the issue names, and every writer must
still run the structure, size and link checks of what it reads (no hang, no huge
allocation), and never copy or mark a state other than the one it checked:

* a forged mark: the lock file written by hand to name the current state of a session that
  holds an external link to a FIFO (the hang class) or a dataset claiming 2**40 elements
  (the huge-allocation class): ``assist``, ``fit`` and ``record --from-csv`` are exit 4
  within seconds;
* an edit between the writer's check and its kernel copy (in process, deterministic): the
  change is refused (exit 4) and nothing is written or marked;
* a source that changed during the copy: refused the same way.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np
import pytest

from hardening_helpers import lock_file, run, two_demo_fit
from rlfd_cli.errors import IntegrityError
from rlfd_cli.files.sealing import seal
from rlfd_cli.files.session_store import SessionWriter, _mark_of
from rlfd_cli.files.verified_mark import file_state, write_lock_text

NEW_CSV = "t,x1,x2,f1,f2\n" + "".join(f"{i * 0.001:.3f},{i * 1e-4:.4f},0.0,0,0\n"
                                      for i in range(50))


@pytest.fixture(scope="module")
def fitted(tmp_path_factory) -> Path:
    return two_demo_fit(tmp_path_factory.mktemp("fitted"))


def _reseal(h5: h5py.File) -> None:
    seal(h5)
    h5.visititems(lambda _, item: seal(item))


def fifo_link(folder: Path) -> None:
    os.mkfifo(folder / "pipe")
    with h5py.File(folder / "s.h5", "r+") as h5:
        h5["demonstrations/demo_001/extra"] = h5py.ExternalLink("pipe", "/profile/yaml")
        _reseal(h5)


def huge_dataset(folder: Path) -> None:
    with h5py.File(folder / "s.h5", "r+") as h5:
        h5["demonstrations/demo_001"].create_dataset("huge", shape=(2**40,), dtype="f8",
                                                     chunks=(2**20,))
        _reseal(h5)


def forge_mark(session: Path) -> None:
    """Write the lock file as a writer that checked this very state would have."""
    with h5py.File(session, "r", locking=False) as h5:
        mark = _mark_of(h5, file_state(h5.id.get_vfd_handle()))
    assert mark is not None
    fd = os.open(lock_file(session), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        write_lock_text(fd, "pid 1: forged", mark)
    finally:
        os.close(fd)


COMMANDS = {"assist": ["assist", "s.h5", "--trials", "1", "--unchecked"],
            "fit": ["fit", "s.h5", "--k", "2"],
            "record": ["record", "s.h5", "--from-csv", "new.csv"]}


@pytest.mark.slow
@pytest.mark.parametrize("damage", [fifo_link, huge_dataset], ids=lambda f: f.__name__)
@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_forged_mark_does_not_skip_the_structure_checks(tmp_path, fitted, damage, command):
    (tmp_path / "s.h5").write_bytes(fitted.read_bytes())
    (tmp_path / "new.csv").write_text(NEW_CSV)
    damage(tmp_path)
    forge_mark(tmp_path / "s.h5")
    before = (tmp_path / "s.h5").read_bytes()
    done = run(*COMMANDS[command], cwd=tmp_path, timeout=60)  # a hang fails here
    assert done.returncode == 4, done.stderr
    assert "Traceback" not in done.stderr and "this is a fault" not in done.stderr
    assert (tmp_path / "s.h5").read_bytes() == before


def test_an_edit_between_the_check_and_the_copy_is_refused(tmp_path, fitted):
    session = tmp_path / "s.h5"
    session.write_bytes(fitted.read_bytes())
    with SessionWriter(session, ["test"]) as writer:
        writer.verify_once()
        with h5py.File(session, "r+") as h5:  # another program, between check and copy
            h5.attrs["note"] = "edited"
            seal(h5)
        edited = session.read_bytes()
        with pytest.raises(IntegrityError, match="changed while rlfd was reading it"), \
                writer.change("note", "a change") as h5:
            h5.attrs["x"] = 1
    assert session.read_bytes() == edited  # nothing written
    text = lock_file(session).read_text()
    with h5py.File(session, "r") as h5:
        state = file_state(h5.id.get_vfd_handle())
    assert json.dumps(state)[1:-1] not in text  # the edited state was never marked


def test_a_source_that_changes_during_the_copy_is_refused(tmp_path, fitted, monkeypatch):
    from rlfd_cli.files import session_store

    session = tmp_path / "s.h5"
    session.write_bytes(fitted.read_bytes())
    real = session_store.copy_file

    def copy_while_written(source: Path, target: Path):
        before, _ = real(source, target)
        with open(source, "r+b") as handle:  # grows while "being copied"
            handle.seek(0, os.SEEK_END)
            handle.write(np.zeros(8).tobytes())
        fd = os.open(source, os.O_RDONLY)
        try:
            return before, file_state(fd)
        finally:
            os.close(fd)

    monkeypatch.setattr(session_store, "copy_file", copy_while_written)
    with SessionWriter(session, ["test"]) as writer, pytest.raises(IntegrityError), \
            writer.change("note", "a change") as h5:
        h5.attrs["x"] = 1
    assert not list(tmp_path.glob(".s.h5.*.tmp"))

"""A session reached through a second name is one session for locking (issue 19 item 7).
A bind-mounted folder shares its lock file under both names; a file bind mount (a mount point
that is a file) is refused before anything is written: its two names would be locked apart
and a commit, a rename onto a mount point, fails with EBUSY."""

from __future__ import annotations

import shutil
from pathlib import Path

from conftest import run_cli
from rlfd_cli.files import session_store
from rlfd_cli.files.session_store import mount_points

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "session.h5"


def test_mountinfo_is_parsed_with_its_escapes(tmp_path):
    info = tmp_path / "mountinfo"
    info.write_text(
        "22 1 8:1 / / rw,relatime shared:1 - ext4 /dev/sda1 rw\n"
        "40 22 8:1 /data/S.h5 /home/u/a\\040b/T.h5 rw - ext4 /dev/sda1 rw\n")
    assert mount_points(str(info)) == {"/", "/home/u/a b/T.h5"}
    assert mount_points(str(tmp_path / "missing")) == set()


def test_a_session_that_is_a_mount_point_is_refused_before_writing(tmp_path, monkeypatch):
    session = tmp_path / "T.h5"
    shutil.copyfile(SAMPLE, session)
    before = session.read_bytes()
    monkeypatch.setattr(session_store, "mount_points", lambda: {str(session.resolve())})
    done = run_cli("note", session, "through the second name")
    assert done.returncode == 2, done.stderr
    assert "the session file is a mount point (a bind mount of another file)" in done.stderr
    assert session.read_bytes() == before
    assert not list(tmp_path.glob(".T.h5.*.tmp"))


def test_a_session_that_is_not_a_mount_point_is_written(tmp_path, monkeypatch):
    session = tmp_path / "S.h5"
    shutil.copyfile(SAMPLE, session)
    monkeypatch.setattr(session_store, "mount_points", lambda: {"/", str(tmp_path)})
    done = run_cli("note", session, "a folder that is a mount point is fine")
    assert done.returncode == 0, done.stderr

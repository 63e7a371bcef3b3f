"""Each group's seal covers its members' names (``members_sha256``): a trial, run, check or
model deleted, renamed or added outside rlfd is refused by verify, by the writers and by the
readers that list a group, with and without a seal key."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import h5py
import pytest

from conftest import run_cli
from rlfd_cli.files.sealing import MEMBERS, members_digest

ROOT = Path(__file__).resolve().parents[1]
TASK = str(ROOT / "sample_data" / "task_two_gaps.yaml")
PROFILE = str(ROOT / "profiles" / "paper.yaml")


@pytest.fixture(scope="module")
def checked(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A session of 3 demonstrations, fitted, with a failed and then a passed check."""
    path = tmp_path_factory.mktemp("members") / "s.h5"
    for args in (("record", path, "--profile", PROFILE, "--task", TASK, "--trials", "3"),
                 ("fit", path, "-q"),
                 ("check", path, "--runs", "4", "--workers", "1", "-q"),
                 ("check", path, "--runs", "4", "--workers", "1", "-q")):
        assert run_cli(*args).returncode in (0, 8)
    return path


def copy_of(session: Path, tmp_path: Path) -> Path:
    target = tmp_path / "s.h5"
    shutil.copyfile(session, target)
    return target


def test_every_group_records_the_digest_of_its_member_names(checked):
    with h5py.File(checked, "r") as h5:
        groups = [h5] + [item for item in _groups(h5)]
        for group in groups:
            names = sorted(name.encode() for name in group)
            expected = hashlib.sha256(b"\n".join(names)).hexdigest()  # the documented rule
            assert group.attrs[MEMBERS] == expected, group.name
            assert members_digest(group) == expected
    assert run_cli("inspect", checked, "--verify").returncode == 0


def _groups(h5: h5py.File) -> list[h5py.Group]:
    found: list[h5py.Group] = []
    h5.visititems(lambda _, item: found.append(item) if isinstance(item, h5py.Group) else None)
    return found


@pytest.mark.parametrize(("change", "named"), [
    (lambda h5: h5.__delitem__("demonstrations/demo_002"), "/demonstrations holds other"),
    (lambda h5: h5.move("demonstrations/demo_001", "demonstrations/demo_009"),
     "/demonstrations holds other"),
    (lambda h5: h5.move("checks/check_002", "checks/check_000"), "/checks holds other"),
    (lambda h5: h5.__delitem__("checks"), "/checks was deleted outside rlfd"),
    (lambda h5: h5.copy("demonstrations/demo_001", "demonstrations/demo_004"),
     "/demonstrations holds other"),
])
def test_a_member_deleted_renamed_or_added_outside_rlfd_is_refused(checked, tmp_path,
                                                                    change, named):
    session = copy_of(checked, tmp_path)
    with h5py.File(session, "r+") as h5:
        change(h5)
    before = session.read_bytes()
    verify = run_cli("inspect", session, "--verify")
    assert verify.returncode == 4 and named in verify.stderr, verify.stderr
    for argv in (("fit", session, "-q"), ("assist", session, "--trials", "1", "--unchecked"),
                 ("record", session, "--task", TASK, "--trials", "1")):
        result = run_cli(*argv)
        assert result.returncode == 4, (argv, result.stderr)
        assert "outside rlfd" in result.stderr and "Traceback" not in result.stderr
    assert session.read_bytes() == before  # nothing written


def test_a_renamed_check_cannot_bring_back_an_older_pass(checked, tmp_path):
    """The gate reads the latest check by name: renaming a later failed check below an older
    passed one would make the pass the latest. The listing of /checks refuses it."""
    session = copy_of(checked, tmp_path)
    with h5py.File(session, "r+") as h5:
        h5.move("checks/check_002", "checks/check_000")
    result = run_cli("assist", session, "--trials", "1")
    assert result.returncode == 4 and "/checks holds other members" in result.stderr


def test_the_members_are_under_a_seal_key(checked, tmp_path, monkeypatch):
    session = copy_of(checked, tmp_path)
    key = tmp_path / "key"
    monkeypatch.setenv("RLFD_SEAL_KEY_FILE", str(key))
    assert run_cli("key", "init").returncode == 0
    assert run_cli("key", "seal", session).returncode == 0
    with h5py.File(session, "r+") as h5:  # delete, and put the digest right without the key
        del h5["demonstrations/demo_002"]
        h5["demonstrations"].attrs[MEMBERS] = members_digest(h5["demonstrations"])
    result = run_cli("inspect", session, "--verify")
    assert result.returncode == 4 and "/demonstrations" in result.stderr, result.stderr


def test_a_group_sealed_before_members_were_recorded_still_reads(checked, tmp_path):
    """Sessions made before members_sha256 have none: they read as before, and the next
    commit records the members of what it touches."""
    from rlfd_cli.files.sealing import seal

    session = copy_of(checked, tmp_path)
    with h5py.File(session, "r+") as h5:
        for group in [h5, *_groups(h5)]:
            del group.attrs[MEMBERS]
            seal(group)  # as an older rlfd sealed it (seal() records the members again)
            del group.attrs[MEMBERS]
            group.attrs["attrs_sha256"] = _plain_seal(group)
    assert run_cli("inspect", session, "--verify").returncode == 0
    assert run_cli("record", session, "--task", TASK, "--trials", "1").returncode == 0
    with h5py.File(session, "r") as h5:
        assert h5["demonstrations"].attrs[MEMBERS] == members_digest(h5["demonstrations"])
    assert run_cli("inspect", session, "--verify").returncode == 0


def _plain_seal(group: h5py.Group) -> str:
    from rlfd_cli.files.sealing import attrs_digest

    return attrs_digest(group)
